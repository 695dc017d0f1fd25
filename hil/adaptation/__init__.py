"""Alpha blending of two demonstrations, eqs. (10)-(18)."""
