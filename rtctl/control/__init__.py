"""Controllers (PDGC, classical PID), the inverse servo model and the reference limits. Pure: no I/O, no clock."""
