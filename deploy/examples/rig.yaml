# Example rig config for the service: copy to /etc/rtctl/rig.yaml and edit. Only what differs from
# the built-in default (rtctl/defaults/rig.yaml) is given; it is merged over the default key by key,
# unknown keys are rejected. Check it with: rtctl check-config /etc/rtctl/rig.yaml
schema_version: 1
rig_id: hall2-mb6                # checked against the calibration file

driver:
  backend: can                   # the rig's CAN bridge (docs/bridge-protocol.md)
  can:
    interface: socketcan
    channel: can0
    bitrate: 1000000

control:
  calibration_file: /var/lib/rtctl/calibration.yaml   # written by rtctl calibrate

executive:
  rt_priority: 80                # needs LimitRTPRIO (the unit sets 90)
  helper_rt_priority: 1          # the service and telemetry threads at SCHED_FIFO 1 while the loop runs:
                                 # one holding the GIL is never left waiting behind other processes
  cpu_affinity: [1]              # the CPU the unit's CPUAffinity= gives; isolcpus=1 if you can
  lock_memory: true

telemetry:
  blackbox_dir: /var/lib/rtctl/blackbox
  record_dir: /var/lib/rtctl/recordings   # `rtctl record start NAME`: plain names only, never overwritten

service:
  socket_path: /run/rtctl/control.sock   # RuntimeDirectory=rtctl creates /run/rtctl
  socket_group: rtctl            # operators in group rtctl may run rtctl status/engage/park/...
  socket_mode: "0660"
  shutdown_timeout_s: 60.0       # keep TimeoutStopSec of the unit above twice this
  host:
    enabled: true                # the simulator host drives the platform over UDP
    bind_address: 127.0.0.1      # the interface facing the host (127.0.0.1: host on this machine)
    port: 7410
    source_address: 127.0.0.1    # only datagrams from this address are accepted
    stream_timeout_s: 0.5        # host silent this long while engaged: hold, then park
    interpolation_delay_s: 0.035 # >= one host period (60 Hz: 16.7 ms) plus its jitter
