# Hardware in the loop over a serial line against the bridge emulator on a pty:
#   rtctl bridge-sim --transport serial --config deploy/examples/hil-serial.yaml &
#   rtctl run --config deploy/examples/hil-serial.yaml --allow-uncalibrated --duration 10
# bridge-sim creates a pty and links its slave end at driver.serial.port; the daemon opens that
# path with pyserial as it would open /dev/ttyUSB0 on the rig.
driver:
  backend: serial
  # The rig's values, except where the emulator's host makes it impossible, each measured on a
  # shared 2-core VM (docs/hil.md). The daemon and the emulator run at SCHED_FIFO on CPUs of their
  # own (executive.cpu_affinity; bridge-sim takes the others), but the VM still freezes a CPU now
  # and then (kernel sections of other processes, the VM host): over 14 runs the emulator stalled
  # up to 20-400 ms, the daemon's CPU up to 17 ms. A freeze of the emulator is no rig time (it
  # skips it), but the daemon sees it as missing answers, so the limits ride out 40 ms of it;
  # the e2e test runs again only a fault that a longer measured stall explains.
  hardware_watchdog_ms: 50.0   # rig 5: the daemon's CPU froze up to 17 ms (a stall watcher above it)
  error_limit: 160             # rig 10: 40 ms without answers (+2 per read out of budget, +2 per late answer)
  read_budget_ms: 0.8          # the rig's; measured p99 round trip at start-up above it: raised (driver.link)
  serial:
    port: /tmp/rtctl-bridge.pty
    baudrate: 2000000
executive:
  rt_priority: 85              # above any other loop on the machine (80 by default), as bridge-sim
  cpu_affinity: [0]            # the loop's CPU; bridge-sim pins the emulator to the others
  helper_rt_priority: 1        # the telemetry thread at SCHED_FIFO 1 on CPU 0: without it the loop woke
                               # 22-25 ms late (GIL held by a preempted thread), with it 2.8-3.0 ms
  spin_margin_s: 0.0           # no spinning: on a VM the host charges it and freezes us sooner
  overrun_fault_count: 40      # rig 5: a stalled emulator makes each read use its whole budget, 40 ms
safety:
  stale_frames_max: 40         # rig 10: 40 ms of a stalled emulator
power_unit:
  # bridge protocol v2 (driver.protocol_version, the default) carries the power unit's I/O: the
  # daemon drives the rig's pump and dump valve through the bridge, whose own watchdog opens the dump
  # valve when the daemon falls silent (docs/bridge-protocol.md). With protocol_version: 1 say
  # dump_valve: none, or ENGAGE is refused.
  dump_valve: driver
  manifold_open_time_s: 0.3    # the pilot opens the blocking manifold after the dump valve closes
