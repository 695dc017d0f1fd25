"""Sequential impedance estimation, eqs. (7)-(9)."""
