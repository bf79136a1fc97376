# Hardware in the loop over CAN against the bridge emulator (no rig, no vcan needed):
#   rtctl bridge-sim --transport can --config deploy/examples/hil-can.yaml &
#   rtctl run --config deploy/examples/hil-can.yaml --allow-uncalibrated --duration 10
# The daemon uses the real python-can stack; udp_multicast carries the frames between the two
# processes over loopback (as root, bridge-sim adds the loopback multicast route if it is missing).
# On the rig: interface socketcan, channel can0, and the default 5 ms watchdog.
driver:
  backend: can
  hardware_watchdog_ms: 20.0   # the emulator is a Python process on a shared machine:
  error_limit: 40              # its answers are late now and then (on the rig: 5 ms and 10)
  read_budget_ms: 0.5          # leave the executive half the period when an answer is late
  can:
    interface: udp_multicast
    channel: 239.74.163.2
    udp_port: 43113
    fd: false
sim:
  valve_null_bias_ma: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # the emulated rig's valves are nulled (no calibration file needed)
