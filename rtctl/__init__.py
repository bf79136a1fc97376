"""rtctl: real-time PDGC controller for hydraulic 6-DOF Gough–Stewart motion platforms."""

__version__ = "0.1.0"
