"""The cage certificate: homology loops of the solid, linking numbers, ranking and merging of rings, the classification of a ring as a cage."""
