# Hardware in the loop over a serial line against the bridge emulator on a pty:
#   rtctl bridge-sim --transport serial --config deploy/examples/hil-serial.yaml &
#   rtctl run --config deploy/examples/hil-serial.yaml --allow-uncalibrated --duration 10
# bridge-sim creates a pty and links its slave end at driver.serial.port; the daemon opens that
# path with pyserial as it would open /dev/ttyUSB0 on the rig.
driver:
  backend: serial
  hardware_watchdog_ms: 20.0   # the emulator is a Python process on a shared machine:
  error_limit: 40              # its answers are late now and then (on the rig: 5 ms and 10)
  read_budget_ms: 0.5          # leave the executive half the period when an answer is late
  serial:
    port: /tmp/rtctl-bridge.pty
    baudrate: 2000000
sim:
  valve_null_bias_ma: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # the emulated rig's valves are nulled (no calibration file needed)
