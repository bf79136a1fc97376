# Hardware in the loop over a serial line against the bridge emulator on a pty:
#   rtctl bridge-sim --transport serial --config deploy/examples/hil-serial.yaml &
#   rtctl run --config deploy/examples/hil-serial.yaml --allow-uncalibrated --duration 10
# bridge-sim creates a pty and links its slave end at driver.serial.port; the daemon opens that
# path with pyserial as it would open /dev/ttyUSB0 on the rig.
driver:
  backend: serial
  hardware_watchdog_ms: 250.0  # daemon and emulator share a virtual machine that the host freezes for
  error_limit: 400             # 10-200 ms now and then (on the rig: 5 ms and 10; see README, bridge)
  read_budget_ms: 0.5          # leave the executive half the period when an answer is late
  serial:
    port: /tmp/rtctl-bridge.pty
    baudrate: 2000000
executive:
  spin_margin_s: 0.0           # no spinning: on a VM the host charges it and freezes us sooner
  overrun_fault_count: 200     # a freeze of the VM is a run of late cycles (rig default: 5)
safety:
  stale_frames_max: 200        # and of reads the frozen emulator did not answer (rig default: 10)
sim:
  valve_null_bias_ma: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # the emulated rig's valves are nulled (no calibration file needed)
