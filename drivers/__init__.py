"""Hardware drivers: the CAN and serial bridges to the rig's D/A and A/D boards, speaking the
bridge protocol of docs/bridge-protocol.md behind the driver contract (rtctl/driver.py).

They are built through the one backend registry, :func:`rtctl.backends.create_driver`."""
