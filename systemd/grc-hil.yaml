# /etc/grc-hil/grc-hil.yaml — configuration of the grc-hil loop daemon (`grc-hil run`).
# Values are an example: a two-axis gantry on a CAN bus and a hydraulic wheel motor behind an
# EtherCAT-in-UDP slave (or the emulator: systemd/grc-hil-emulator.service).
node: rig1                    # Zenoh keys grc/<node>/..., MCAP file names

loop:
  rate_hz: 1000               # one cycle per millisecond for every axis
  spin_s: 0.0002              # sleep until 200 µs before each deadline, busy-wait the rest
  overrun: skip               # skip: move on to the next future deadline, count the missed ones
                              # catch_up: run late cycles at once (at most catch_up_max behind)
  catch_up_max: 10
  stats_window: 10000         # cycles in the sliding timing statistics (10 s at 1 kHz)
  status_interval_s: 1.0      # STATUS= line in `systemctl status` and timing telemetry

realtime:
  policy: fifo                # other | fifo | rr   (the unit already starts the daemon as fifo 80)
  priority: 80                # 1..99
  # cpus: [3]                 # pin the loop to an isolated core
  mlockall: true              # lock all memory: no page faults inside a cycle
  gc: idle                    # auto | freeze | idle (collect only in idle time after a cycle)
  switch_interval_s: 0.0002   # a telemetry/log thread keeps the GIL from the loop <= 200 µs
  timer_slack_ns: 1000        # sleeps end within 1 µs of the asked time (SCHED_OTHER: 50 µs)
  required: false             # true: refuse to start when a setting cannot be applied

axes:
  - name: x
    profile: pmsm_linear_eda  # a shipped profile name or a path, e.g. /etc/grc-hil/profiles/x.yaml
    bus: socketcan:channel=can0
    group: gantry             # a fault in one axis of a group faults the whole group
    autostart: true           # READY -> RUNNING by itself; false: wait for a start request
    safety:
      error_burst: 10         # FAULT when more than 10 bus errors ...
      error_window: 100       # ... arrive within 100 cycles
      lost_streak: 3          # FAULT when lost cycles are reported in 3 consecutive cycles
  - name: y
    profile: pmsm_linear_eda
    bus: socketcan:channel=can0,id_offset=0x10
    group: gantry
  - name: wheel
    profile: hda_wheel_motor
    bus: ecat-udp:host=127.0.0.1,port=34980

telemetry:
  zenoh:
    mode: peer
    listen: [tcp/127.0.0.1:7447]
    connect: []

logging:
  mcap: /var/log/grc-hil      # a directory: one MCAP file per run (writable under the unit)
  rotate_mb: 512
