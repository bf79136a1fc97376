"""Operating the daemon, all off the loop thread: sd_notify, signals, the control socket and the
host UDP pose stream.

The executive sees this package only through :class:`rtctl.service.loop_link.LoopLink` (a bounded
command queue it polls once per cycle, a status snapshot it publishes, a heartbeat it bumps) and
:class:`rtctl.service.hoststream.HostPoseSource` (a setpoint source it samples once per cycle).
"""
