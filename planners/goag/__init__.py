"""GOAG-style object-agnostic, unconditioned contact-map planner (see README.md)."""
