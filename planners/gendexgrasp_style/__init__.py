"""GenDexGrasp-style planner: a hand-agnostic contact-map CVAE on the object and an Adam fit of the hand to the map."""
