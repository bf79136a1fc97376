# Built-in default rig: the paper's Table 1 plus the defaults of shared/notes/paper-notes.md for
# everything the paper leaves out. A user config gives only what differs; it is merged over this
# file key by key, and unknown keys are rejected. SI units everywhere (the unit is in the key);
# valve currents in mA. Ranges are enforced by rtctl/config/schema.py.
schema_version: 1
rig_id: paper-rig              # checked against calibration files
gravity_mps2: 9.80665

geometry:                      # Table 1 of the paper
  upper_joint_radius_m: 0.56
  lower_joint_radius_m: 1.2
  upper_joint_spacing_m: 0.26  # chord between the two joints of a pair
  lower_joint_spacing_m: 0.45
  neutral_leg_length_m: 1.830  # all six legs at pose 0
  stroke_min_m: -0.37          # about the neutral length
  stroke_max_m: 0.37
  # Surveyed joints replace the Table 1 layout when given: six [x, y, z] rows each.
  # upper: body frame (origin = centre of the upper joint plane); lower: base frame.
  upper_joints_m: null
  lower_joints_m: null

platform:                      # upper platform with payload
  mass_kg: 2940.0
  inertia_kgm2: [217.37, 217.37, 266.75]   # principal, about the centre of mass, body axes
  com_m: [0.0, 0.0, 0.25]                  # centre of mass in the body frame

legs:                          # per actuator: cylinder (hinged at the base) and piston rod
  cylinder_mass_kg: 32.0
  rod_mass_kg: 16.0
  cylinder_inertia_kgm2: 3.2   # transverse, about its own centre of mass
  rod_inertia_kgm2: 1.6
  cylinder_com_from_lower_joint_m: 0.55
  rod_com_from_upper_joint_m: 0.5

hydraulics:
  supply_pressure_pa: 21.0e6
  return_pressure_pa: 0.0
  oil_density_kgpm3: 870.0
  bulk_modulus_pa: 0.8e9
  piston_area_m2: 1.5268e-3    # symmetric cylinder, bore 63 mm, rod 45 mm
  total_volume_m3: 1.5e-3      # both chambers and lines
  leakage_m3_per_s_pa: 1.0e-12 # C_te, total (internal) leakage
  viscous_friction_ns_per_m: 4000.0
  coulomb_friction_n: 400.0
  breakaway_friction_n: 600.0

valve:                         # MOOG-class two-stage servovalve
  rated_current_ma: 40.0
  rated_flow_m3ps: 6.3333e-4   # 38 L/min at the rated valve drop
  rated_drop_pa: 7.0e6
  natural_frequency_hz: 120.0
  damping_ratio: 0.7
  flow_pressure_coeff_m3_per_s_pa: 0.0   # K_c of eq. 16 at null (critically lapped: 0)

sensors:                       # what the A/D and D/A boards see
  length_adc_bits: 16          # over [length_min_m, length_max_m]
  length_min_m: 1.44
  length_max_m: 2.22
  length_noise_m: 3.0e-6       # 1 sigma
  pressure_adc_bits: 16        # over [-pressure_full_scale_pa, +pressure_full_scale_pa]
  pressure_full_scale_pa: 25.0e6
  pressure_noise_pa: 2.0e4
  dac_bits: 12                 # valve command over +/- rated current
  supply_full_scale_pa: 40.0e6 # bridge protocol v2: supply pressure over [0, this]
  oil_temperature_min_c: -20.0 # bridge protocol v2: oil temperature over [min, max]
  oil_temperature_max_c: 130.0

control:
  controller: pdgc             # pdgc | pid
  calibration_file: null       # valve null calibration (rtctl calibrate); null: none
  pdgc:
    position_gain_per_s: 25.0  # k_p: commanded leg velocity per m of length error
    derivative_gain: 0.0       # k_d: commanded leg velocity per m/s of error rate (dimensionless)
    velocity_feedforward: true     # eq. 20's A*s*L term (local velocity compensation)
    leakage_compensation: true     # eq. 20's (K_c + C_te) * F/A term, from G*
    inverse_dynamics_feedforward: true    # beyond the paper: M*, V* terms, not only G*, and the compressibility flow
    payload_estimation: true              # beyond the paper: estimate payload at rest
    derivative_filter_hz: 50.0     # first-order filter of the measured leg velocity (k_d term)
    payload_time_constant_s: 1.0   # payload estimate: averaging time constant
    payload_speed_limit_mps: 0.005 # ... updated only while every leg is slower than this
    friction_feedforward: true     # beyond the paper: the nominal Coulomb friction along the desired leg velocity
    friction_velocity_mps: 0.002   # ... as F_c*tanh(v/this): a reversal ramps the force over about 2x this
    # Online valve-null estimate while ENGAGED (beyond the paper): while every leg is slower than
    # null_estimation_speed_mps, the position term's current is what the null leaves unexplained.
    # off | warn (estimate, report, warn past null_drift_warning_ma) | correct (also apply it, at most
    # null_estimation_rate_ma_per_s and within +/- null_estimation_max_ma)
    null_estimation: "off"        # quoted: YAML reads a bare off as false
    null_estimation_time_constant_s: 5.0
    null_estimation_max_ma: 0.8    # 2 % of rated: a null that drifts further needs rtctl calibrate
    null_estimation_rate_ma_per_s: 0.01   # 20 x an oil-temperature drift of 0.3 mA in 10 min
    null_estimation_speed_mps: 0.005  # ... estimated while every desired leg speed is under this
    null_drift_warning_ma: 0.2
  pid:
    proportional_gain_per_s: 25.0  # same k_p as PDGC, as in the paper
    integral_gain_per_s2: 2.5
    derivative_gain: 0.0
    derivative_filter_hz: 50.0
    integral_limit_ma: 10.0        # anti-windup clamp of the integral term
  limits:                      # every reference is checked against these before it is used
    stroke_margin_m: 0.01      # legs stay this far inside the stroke
    linear_velocity_mps: 0.5   # per axis, surge/sway/heave
    angular_velocity_radps: 0.5        # per component of omega (about 29 deg/s)
    linear_acceleration_mps2: 10.0     # about 1 g
    angular_acceleration_radps2: 5.0
  motion:                      # pose-space motion generator (rtctl/control/motion.py, docs/motion.md)
    enabled: true
    linear_velocity_mps: 0.4   # nominal; scaled down on each plan until no leg needs more than
    angular_velocity_radps: 0.4        # valve_margin of what its valve delivers at its load
                               # (every bound here at most 90 % of control.limits: the limiters
                               # downstream then pass the generated motion unchanged)
    linear_acceleration_mps2: 4.0
    angular_acceleration_radps2: 4.0
    linear_jerk_mps3: 200.0    # 0 -> 4 m/s2 in 20 ms (40 before: 1 mm of a 60 Hz host step 81 -> 59 ms)
    angular_jerk_radps3: 40.0  # 200 overshoots the full step's pitch by 0.101 deg (bound 0.1)
    leg_acceleration_mps2: 6.0
    short_move_jerk_factor: 3.0  # a move from rest of d <= short_move_m_rad gets min(3, 0.06/d) x the jerk:
    short_move_m_rad: 0.06       #   1 mm of a 20 mm host step 34 -> 28 ms (every move at 400: ACT_RUNAWAY)
    valve_margin: 0.8
    envelope_action: limit     # a target beyond the workspace: limit (never a fault) or fault (ENVELOPE)
  dac_noise_shaping: true      # round to the D/A grid with error diffusion (both controllers)
  # Dynamic pressure feedback (both controllers): flow -K_pf * (p_L - p_model - lowpass). It damps
  # the 4.7 Hz oil-column modes from zeta ~ 0.05 (friction and leakage alone: loop gain at most
  # ~2 1/s) to ~0.7, which lets the position loop run at 25 1/s (controllers refuse gains above
  # 0.8 * 2 * zeta * omega); high-passed, so the static load is left alone.
  pressure_feedback_m3_per_s_pa: 2.0e-11
  pressure_feedback_hz: 0.5

fk:
  tolerance_m: 1.0e-10         # stop when max |delta l| <= tolerance
  max_iterations: 30
  max_condition_number: 1.0e6  # Jacobian condition number above this: near-singular

calibration:                   # valve null calibration: rtctl calibrate (README "Valve null calibration")
  max_age_s: 2592000.0         # 30 days; rtctl run refuses an older calibration file
  hold_pose_m_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # surge, sway, heave m; roll, pitch, yaw rad
  load_poses_m_rad:            # offsets from the hold pose; yaw +-0.2 rad loads alternate legs
    - [0.0, 0.0, 0.0, 0.0, 0.0, 0.2]    #   at 0.74x / 1.26x of their neutral load, which separates
    - [0.0, 0.0, 0.0, 0.0, 0.0, -0.2]   #   each leg's leakage from its null
  move_time_s: 2.0             # S-curve between poses
  settle_s: 1.0                # after each move, before measuring
  measure_s: 6.0               # flow-balance averaging per pose
  block_s: 0.5                 # sub-windows whose scatter gives the noise uncertainty
  window_m: 0.003              # a leg further than this from its reference length: abort
  max_duration_s: 60.0         # the whole procedure (moves, settles, measurements)
  dither_dac_lsb: 1.0          # triangle dither amplitude in D/A steps: averages below one step
  dither_hz: 50.0
  leakage_prior_uncertainty: 0.5   # relative 1-sigma of hydraulics.leakage (+ valve K_c) per leg
  max_uncertainty_ma: 0.04     # expanded (k = 2) null uncertainty above this: refused
  reference_lengths_m: null    # surveyed leg lengths when settled: measure transducer zeros there
  sensor_zero_s: 1.0           # averaging time for the transducer zeros

# Values under sim: are the simulated plant's hidden truths. Only sim_backend reads them.
sim:
  valve_null_bias_ma: null     # six values, or null: seeded random within +/- null_bias_fraction
  null_bias_fraction: 0.02     # of rated current
  payload_mass_factor: 1.0     # true payload mass / nominal (robustness study: 1.12)
  payload_com_offset_m: [0.0, 0.0, 0.0]   # true CoM minus nominal, body frame
  valve_null_drift_ma_per_s: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # the null bias moves this fast (oil temperature)
  friction_scatter: 0.1        # relative 1-sigma scatter of friction per leg
  leakage_scatter: 0.1         # relative 1-sigma scatter of leakage per leg
  length_offset_scatter_m: 0.0 # 1-sigma per-sensor length offset
  pressure_offset_scatter_pa: 0.0
  substep_s: 5.0e-4            # internal RK4 step (2 per 1 ms step; stiffest mode ~1.7e3 1/s, so h*lambda < 0.9)
  settled_stroke_m: -0.35      # the settled (parked) position: every leg this far from neutral
  end_stop_stiffness_npm: 5.0e7
  end_stop_damping_nspm: 2.0e5
  # The joints' angle limits: beyond this rotation of the platform from pose 0 (tilt or yaw; the
  # axis-angle magnitude) a cushioned restoring moment acts, so that a runaway cannot turn the
  # platform through a singularity while all legs are still inside their stroke.
  rotation_stop_rad: 0.6       # about 34 deg; the experiments rotate a few degrees
  rotation_stop_stiffness_nm_per_rad: 1.6e7   # ~ end-stop stiffness x (upper joint radius)^2
  rotation_stop_damping_nms_per_rad: 6.0e4
  power_unit:                  # the simulated hydraulic power unit (sim_backend/power_unit.py)
    initial: pressurised       # pressurised (pump already running) | depressurised
    initial_pressure_pa: 0.0   # the supply at the start when depressurised
    pump_flow_m3ps: 3.0e-3     # 180 L/min at full stroke
    compensator_band_pa: 0.5e6 # full flow 0.5 MPa below hydraulics.supply_pressure_pa, none at it
    pump_spin_time_s: 0.2
    relief_pressure_pa: 23.0e6
    relief_gain_m3_per_s_pa: 1.0e-8
    accumulator_volume_m3: 0.02    # 20 L of gas at the precharge
    precharge_pa: 10.0e6
    gas_exponent: 1.4          # adiabatic: a discharge in seconds
    line_volume_m3: 0.005
    dump_orifice_m3_per_s_sqrt_pa: 1.3e-6   # 6 L/s at 21 MPa: the accumulator is empty in ~2 s
    pilot_time_s: 0.08         # the blocking manifold closes over ~0.2 s after the dump valve opens (a soft stop)
    pilot_min_pa: 3.0e6
    descent_flow_m3ps: 3.0e-5  # the descent flow regulators: 20 mm/s down at any load (sized for the
                               # landing: a leg reaching its cushion jolts the others ~20 mm/s above it)
    descent_knee_pa: 1.0e5     # they regulate down to ~1 bar: a leg the descent unloads must keep up (at 5 bar
                               # the light legs lagged, the platform tilted onto the others and hung on them)
    oil_heat_capacity_j_per_k: 3.3e5   # 175 kg of oil
    cooler_w_per_k: 2000.0
    ambient_temperature_c: 40.0
    reference_temperature_c: 40.0
    valve_null_ma_per_k: 0.0   # off: the calibration and tracking figures are measured on fixed nulls; 0.01: 0.4 mA over 40 K
    oil_switch_temperature_c: 70.0
    supply_noise_pa: 2.0e4

service:                       # operator interfaces of the daemon (rtctl/service/)
  socket_path: null   # control socket (rtctl status/engage/park/...); null: control.sock in the runtime directory
  socket_group: null           # group owning the socket (e.g. rtctl); null: the daemon's group
  socket_mode: "0660"          # octal; owner and group read/write
  max_clients: 8               # simultaneous control-socket clients
  max_line_bytes: 4096         # longest request line; longer: error and disconnect
  client_timeout_s: 30.0       # an idle or stalled client is disconnected
  command_timeout_s: 2.0       # the loop must answer a command within this
  shutdown_timeout_s: 60.0     # SIGTERM: park within this, else fault settle and exit 1
  status_period_s: 0.1         # systemd STATUS= refresh
  host:                        # host interface (docs/host-protocol.md, host-moog.md, host-template.md)
    enabled: false
    protocol: rtctl            # rtctl | moog-2000e | template; rtctl serve --host-protocol NAME
    bind_address: 127.0.0.1    # loopback: any other address needs allowed_sources
    port: 7410
    source_address: 127.0.0.1  # the only sender accepted when allowed_sources is empty
    allowed_sources: []        # addresses or CIDR networks of the host(s); anyone else dropped, never answered
    reply_address: ""          # replies to the sender ("") or here
    reply_port: 0              # 0: the sender's port
    moog_neutral_heave_m: 0.0  # moog-2000e: heave (z down) of the neutral pose
    template:                  # protocol: template (FlyPT Mover, SimTools, SimHub)
      preset: flypt-binary16   # custom | flypt-binary16 | simtools-decimal | simhub-binary16
      format: "<255><255><Axis1a><Axis2a><Axis3a><Axis4a><Axis5a><Axis6a>"   # custom only
      bits: 16
      encoding: binary         # binary | decimal | hex
      space: actuator          # actuator (stroke fractions) | pose
      pose_range_m_rad: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]   # pose space: full scale per axis
      start: ""                # the tool's start string: ENGAGE
      stop: ""                 # the tool's stop string: PARK
      transport: udp           # udp | serial
      serial_device: /dev/ttyUSB0
      baud: 115200
    stream_timeout_s: 0.5      # no valid pose for this long while ENGAGED: hold, then park
    interpolation_delay_s: 0.0     # render behind the newest pose (with adaptive_delay: at least this)
    adaptive_delay: true           # ... as far as the stream needs: its period + lateness, measured
    extrapolate: true              # render the newest pose at once (adaptive_delay unused), carried on
                                   # along the host's velocity while it moves smoothly (docs/host-protocol.md)
    max_translation_m: 0.5     # coarse range check per axis; the reference limits still apply
    max_rotation_rad: 0.6
  http:                        # web dashboard (docs/dashboard.md); rtctl serve --http [ADDR:]PORT
    enabled: false
    address: 127.0.0.1         # loopback: reading open to local users; any other address: token for reading too
    port: 8080
    token_file: null   # null: http-token in the runtime directory; the token commands need (header X-Rtctl-Token); 0640, socket_group
    stream_rate_hz: 30.0       # frames per second on /api/stream (the page's update rate)
    plot_rate_hz: 50.0         # ring rows per second sent for the plots (of the loop's 1000)
    status_rate_hz: 5.0        # the full status (timing, counters, calibration) this often in the stream
    max_clients: 8             # simultaneous stream readers
    send_timeout_s: 2.0        # a reader that takes longer to accept a frame is disconnected

driver:                        # the rig's I/O: simulated in-process, or a hardware bridge (docs/bridge-protocol.md)
  backend: sim                 # sim | can | serial
  read_budget_ms: 0.8          # longest a read may block (80 % of the 1 ms period)
  reply_timeout_ms: 500.0      # the bridge must answer the first command within this at start-up
  hardware_watchdog_ms: 5.0    # the bridge nulls and disables the valves after this long without a command
  error_limit: 10              # leaky bucket: +2 per wire error, -1 per good frame; fault at this level
  link_probe_exchanges: 200    # bridges: round trips measured at start-up, one per period (0: none)
  read_budget_policy: raise    # their p99 above read_budget_ms: raise the budget, with a warning | refuse to start
  protocol_version: 2          # bridges: 2 carries the power unit's I/O (pump, dump valve, chain); 1 does not
  can:
    interface: socketcan       # any python-can interface; udp_multicast for the emulator
    channel: can0              # for udp_multicast: the multicast group, e.g. 239.74.163.2
    udp_port: 43113            # udp_multicast only
    bitrate: 1000000           # classic CAN: 56.6 % worst-case load at 1 kHz (docs/bridge-protocol.md)
    fd: false                  # CAN FD: one command and one feedback frame per cycle
    data_bitrate: 5000000      # CAN FD data phase
  serial:
    port: /dev/ttyUSB0
    baudrate: 2000000          # 8N1; a cycle needs about 32 bytes each way
  scaling:                     # board corrections, applied on the host after decoding / before encoding
    length_offset_m: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    pressure_offset_pa: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    valve_polarity: [1, 1, 1, 1, 1, 1]

executive:                     # the real-time loop (rtctl/executive/)
  period_s: 0.001              # 1 kHz, the paper's sample time
  spin_margin_s: 2.0e-4        # sleep to this before each deadline, then spin; 0: pure sleep
  overrun_fault_count: 5       # consecutive overruns (cycle ends past the next deadline) -> FAULT
  rt_priority: 80              # SCHED_FIFO priority of the loop thread; 0: do not ask
  helper_rt_priority: 0        # SCHED_FIFO priority of the other threads while the loop runs (below
                               # rt_priority; on the loop's CPUs if pinned): no GIL priority inversion; 0: leave
  cpu_affinity: null           # e.g. [1]: pin the loop thread; null: leave as is
  lock_memory: true            # mlockall; a failure is a warning, not a crash
  freeze_gc: true              # gc.freeze() and gc.disable() while the loop runs
  timer_slack_ns: 1            # PR_SET_TIMERSLACK of the loop thread; 0: leave
  switch_interval_s: 1.0e-4    # GIL switch interval while the loop runs (default 5 ms)
  cpu_latency_us: 0            # PM QoS request held while the loop runs (/dev/cpu_dma_latency, as
                               # cyclictest does): no CPU idle state slower to leave; null: leave
  powerup_frames: 50           # consecutive good frames before POWER_UP -> IDLE
  powerup_timeout_s: 5.0
  engage_timeout_s: 30.0
  park_timeout_s: 30.0
  settled_tolerance_m: 0.005   # every leg this close to its settled length: settled
  neutral_pose_m_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # where ENGAGE goes
  park_stroke_m: -0.35         # where PARK and the fault settle go: every leg this far from neutral
  estop_action: settle         # settle (controlled descent) | disable (amplifiers off) | null (0 mA, enabled)

safety:                        # the supervisor (rtctl/executive/safety.py)
  leg_velocity_max_mps: 0.6    # commanded leg speed (the valves give about 0.7 m/s unloaded)
  leg_acceleration_max_mps2: 15.0
  engage_velocity_mps: 0.1     # ENGAGING and PARKING, per leg
  engage_acceleration_mps2: 0.2
  settle_velocity_mps: 0.05    # FAULT settle, per leg
  settle_acceleration_mps2: 0.15  # 0.27 s to the settle command (>= one period of the 4.2 Hz mode: no ringing up)
  settle_brake_time_s: 0.4     # a fault while moving: every leg to rest together on a raised-cosine
                               # velocity over at least this (>= 1.5 periods of the 4.2 Hz surge mode,
                               # which an abrupt stop rings at 2.6 x the settle speed) ...
  settle_brake_deceleration_mps2: 1.5   # ... and longer if its peak deceleration would pass this
                               # (0.6 m/s: 0.63 s); shorter only where the soft stroke needs it
  pressure_rail_time_s: 0.1    # a load pressure on its transducer's rail this long: SENSOR_RANGE (a jump
                               # of the host target drove one past 25 MPa for 26 ms: real, not a failure)
  open_loop_settle_fraction: 0.6  # open-loop settle: valve flow for at most 0.6 x the settle speed (a leg
                               # landing jolted the others 12-15 mm/s above their ~40 mm/s descent at 1.0;
                               # at 0.7 the platform's rocking reached 47-48 of the 50 mm/s)
  following_error_max_m: 0.01  # |commanded - measured| leg length while engaged
  length_rate_max_mps: 1.5     # a reading moving faster than this is implausible
  stuck_time_s: 0.2            # a reading frozen this long ...
  stuck_current_ma: 8.0        # ... while its valve is commanded at least this: stuck sensor
  stuck_quiet_time_max_s: 1.0  # frozen under any command for as long as the length noise makes
                               # impossible for a live sensor (P < 1e-12; ~0.56 s here), if <= this
  stale_frames_max: 10         # consecutive reads without a fresh frame
  max_current_ma: 40.0         # output clamp (the valve's rated current)
  pose_limit_m_rad: [0.3, 0.3, 0.3, 0.35, 0.35, 0.5]   # commanded pose kept within +/- these
  soft_stroke_margin_m: 0.02   # commanded legs stay this far inside the stroke (braking look-ahead,
                               # limit3-like); covers the loop's overshoot when the guard stops a leg
  hard_limit_overtravel_m: 0.002   # beyond the stroke by less: an end cushion compressed by the
  pressure_model:              # load pressures against the 13-body model (rtctl/executive/pressure_check.py)
    enabled: true
    filter_hz: 10.0            # the pose's velocity/acceleration filter and the residual's low-pass
    tolerance_pa: 3.0e6        # disagreement: 30 bar ...
    tolerance_fraction: 0.35   # ... + 35 % of the model (an unknown payload: +30 % is 11 of 36 bar)
    persist_s: 0.2
    window_s: 0.5              # the flat and spike checks' window
    flat_model_swing_pa: 5.0e5 # flat: the model moved > 5 bar ...
    flat_fraction: 0.2         # ... and the reading < 20 % of that threshold (1 bar; the noise spans 1.2)
    spike_pa: 2.5e6            # a 25 bar second difference in 1 ms ...
    spike_count: 5             # ... 5 times in the window
                               # resting platform (the plant's reads ~0.1 mm), not a hard-limit fault

power_unit:                    # pump, dump valve and safety chain (rtctl/executive/power.py, docs/power-unit.md)
  dump_valve: driver           # driver: the backend's dump output | none: the rig has none (ENGAGE then allowed without)
  supply_ready_pa: 18.0e6      # PRESSURISING -> IDLE, and ENGAGE accepted, from here
  supply_low_pa: 12.0e6        # below this while the valves drive: SUPPLY_LOSS (dump)
  depressurised_pa: 1.0e6      # DEPRESSURISING -> IDLE below this
  pump_feedback_time_s: 0.1    # contactor feedback after the pump command, else PUMP_TRIP
  dump_close_delay_s: 0.02     # the pump starts unloaded, then the dump valve closes
  pressurise_timeout_s: 30.0
  manifold_open_time_s: 0.0    # PRESSURISING ends no sooner after the dump valve closed (the blocking manifold's
                               # pilot: 80 ms lag on the simulated rig). 0 here: the embedded rig starts with its
                               # manifold open; over a bridge 0.3 (deploy/examples/hil-*.yaml), where an ENGAGE
                               # at once met it 5-55 % open (a 19-36 mm following error)
  depressurise_timeout_s: 30.0
  depressurise_after_park: false   # true: every PARK goes on to DEPRESSURISING; false: the supply stays up
                               # between host sessions (a host's next ENGAGE needs it), rtctl depressurise ends it;
                               # rtctl run depressurises at the end of its session either way
  accumulator_check_from_pa: 11.0e6   # the precharge check: the charge from here (the precharge, 100 bar, +10 %) ...
  accumulator_charge_min_s: 1.2       # ... to supply_ready_pa faster than this: ACCUMULATOR. The simulated rig's
                               # 20 L on its 180 L/min pump: 1.9 s; the gas at half its precharge 1.1 s, lost 0.1 s
  oil_temperature_max_c: 65.0  # above: OVER_TEMPERATURE (dump)
  runaway_speed_margin_mps: 0.1   # ACT_RUNAWAY: a leg this much faster than its valve command explains,
  runaway_time_s: 0.03            #   or against it, for this long (dump)
  runaway_window_s: 0.04       # the check's leg speed and its command: both averaged over this (a braked leg coasts)

telemetry:                     # ring buffer, black box, event log (rtctl/executive/telemetry.py)
  ring_s: 12.0                 # every cycle kept this long, in memory
  blackbox_s: 10.0             # the last this-many seconds are written on every fault
  blackbox_dir: rtctl-blackbox # relative to the working directory
  record_dir: null             # `record start NAME` writes NAME.bin/.json here (plain names only, never
                               # overwritten, mode 0640); null: $STATE_DIRECTORY, else the working directory
  event_queue_size: 4096       # loop -> logger hand-off; overflow is dropped and counted
  log_json: true               # structlog JSON events on stdout
  max_file_mb: 256             # a recording part past this size (MB) is closed, the next begins
  max_files: 20                # parts of one recording kept (the oldest deleted); never black boxes

cueing:                        # MDA mode: the classical washout (rtctl/control/washout.py, docs/cueing.md)
                               # rig-derived: `rtctl cueing tune` from the textbook start (WashoutParams())
  translational_scale: [0.78, 1.0, 0.625]        # x, y, z; axes: x forward, y left, z up
  translational_limit_mps2: [4.0, 4.0, 4.0]      # bends over from half this
  translational_hp_omega_radps: [5.0, 5.0, 1.15]
  translational_hp_zeta: [1.0, 1.0, 1.0]
  translational_break_radps: [1.5, 1.5, 0.19]
  tilt_lp_omega_radps: 8.0
  tilt_lp_zeta: 1.0
  tilt_max_rad: 0.2618         # 15 deg
  tilt_rate_max_radps: 0.0523598  # 3 deg/s (a hair under), below the rotation threshold
  rotational_scale: [0.6, 0.96, 1.0]             # roll, pitch, yaw
  rotational_limit_radps: [0.5, 0.5, 0.5]
  rotational_hp_omega_radps: [0.3, 0.3, 0.3]
  rotational_hp_zeta: [1.0, 1.0, 1.0]
  prp_m: [0.0, 0.0, 0.0]       # pilot reference point, platform frame (the upper joint plane's centre)
  handover_s: 2.0
