"""A physical second opinion on a plan's cages: a rope of capsules shaken around the fixed
object in pybullet (the optional extra ``[verify]``)."""
