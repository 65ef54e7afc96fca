"""CoToGrasp: topology-conditioned contact-map CVAE over the canonical workspace (the paper's method)."""
