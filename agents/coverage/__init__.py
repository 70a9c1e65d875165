"""Coverage control of Schwager et al. (circular field of view)."""
