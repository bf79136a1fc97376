# Hardware in the loop over CAN against the bridge emulator (no rig, no vcan needed):
#   rtctl bridge-sim --transport can --config deploy/examples/hil-can.yaml &
#   rtctl run --config deploy/examples/hil-can.yaml --allow-uncalibrated --duration 10
# The daemon uses the real python-can stack; udp_multicast carries the frames between the two
# processes over loopback (as root, bridge-sim adds the loopback multicast route if it is missing).
# On the rig: interface socketcan, channel can0, and the default 5 ms watchdog.
driver:
  backend: can
  hardware_watchdog_ms: 250.0  # daemon and emulator share a virtual machine that the host freezes for
  error_limit: 400             # 10-200 ms now and then (on the rig: 5 ms and 10; see README, bridge)
  read_budget_ms: 0.5          # leave the executive half the period when an answer is late
  can:
    interface: udp_multicast
    channel: 239.74.163.2
    udp_port: 43113
    fd: false
executive:
  spin_margin_s: 0.0           # no spinning: on a VM the host charges it and freezes us sooner
  overrun_fault_count: 200     # a freeze of the VM is a run of late cycles (rig default: 5)
safety:
  stale_frames_max: 200        # and of reads the frozen emulator did not answer (rig default: 10)
sim:
  valve_null_bias_ma: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # the emulated rig's valves are nulled (no calibration file needed)
