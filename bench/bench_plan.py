"""Plan benchmark: `python bench/bench_plan.py [--sizes 5000 20000 100000] [--repeat 5]`.

Prints median stage times on generated bottles, mugs and genus-2 solids and on ../shared/meshes,
each with a same-run baseline (one multi-source Dijkstra) for ratios."""
import sys
from pathlib import Path

# this checkout's package, not whichever one is installed (an editable install of another tree)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rope_caging.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
