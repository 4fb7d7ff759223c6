"""System identification: excitation plans, the rig log format, and the estimation of a rig's
parameters from its logs (casadi + IPOPT on the symbolic plant)."""
