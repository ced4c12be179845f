"""Demo and test objects (tori, mugs, bottles ...) and synthetic depth-camera clouds of them."""
