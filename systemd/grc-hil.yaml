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
  reset_wait_s: 1.0           # a reset (SIGUSR1, Zenoh) of an axis whose drive faulted
                              # asks the drive for a CiA 402 fault reset and waits this long
                              # for it to be back in Operation enabled

realtime:
  policy: fifo                # other | fifo | rr   (the unit already starts the daemon as fifo 80)
  priority: 80                # 1..99
  # cpus: [3]                 # pin the loop to an isolated core
  mlockall: true              # lock all memory: no page faults inside a cycle
  gc: idle                    # auto | freeze | idle (collect only in idle time after a cycle)
  switch_interval_s: 0.0002   # sys.setswitchinterval: a telemetry/log thread keeps the GIL from
                              # the loop <= 200 µs (when left out, `grc-hil run` uses 0.0005)
  timer_slack_ns: 1000        # sleeps end within 1 µs of the asked time (SCHED_OTHER: 50 µs)
  # cpu_dma_latency_us: 0      # hold /dev/cpu_dma_latency at this many µs while running: idle
                              # CPUs stay in shallow C-states and wake in ~1 µs instead of up to
                              # ~1 ms, at the cost of power and heat (dedicated cores: 0). The
                              # device is root-only: install systemd/60-grc-hil-cpu-dma-latency.rules
  required: false             # true: refuse to start when a setting cannot be applied

axes:
  - name: x                   # letters, digits, _ - . (as node): grc/<node>/<axis>/... keys
    profile: pmsm_linear_eda  # a shipped profile name or a path, e.g. /etc/grc-hil/profiles/x.yaml
    # CAN FD, 1 Mbit/s arbitration and 5 Mbit/s data phase: `grc-hil service install` writes
    # /etc/systemd/network/80-grc-hil-can0.network, which brings can0 up at these rates
    # (socketcan takes them from the interface; the spec states them for `grc-hil check`). One PMSM axis sends 6 frames per 1 ms cycle: 81 % of a classical
    # 1 Mbit/s bus in the worst case, 22 % of this one; `grc-hil check` prints the load per bus.
    bus: socketcan:channel=can0,fd=true,bitrate=1000000,data_bitrate=5000000
    group: gantry             # a fault in one axis of a group faults the whole group
    autostart: true           # READY -> RUNNING by itself; false: wait for a start request
    safety:
      error_burst: 10         # FAULT when more than 10 bus errors ...
      error_window: 100       # ... arrive within 100 cycles
      lost_streak: 3          # FAULT when lost cycles are reported in 3 consecutive cycles
  - name: y
    profile: pmsm_linear_eda
    bus: socketcan:channel=can0,fd=true,bitrate=1000000,data_bitrate=5000000,id_offset=0x10
    group: gantry
  - name: wheel
    profile: hda_wheel_motor
    bus: ecat-udp:host=127.0.0.1,port=34980
    # Optional: a joystick drives the ground speed instead of the profile's velocity program.
    # Only for profiles with a velocity reference (reference.error_state x2). Without this
    # key, a profile whose `reference.remote.enabled` is true takes its reference from
    # grc/<node>/<axis>/reference (clamped to remote.min..max, slewed at remote.max_rate,
    # back to remote.safe after remote.deadman_ms without a valid message; needs
    # telemetry.zenoh); otherwise the profile's trajectory runs.
    reference:
      kind: joystick
      source: {kind: js, device: /dev/input/js0}     # Linux joystick API (8-byte js_event)
      # source: {kind: evdev, device: /dev/input/event5}              # python-evdev (extra)
      # source: {kind: j1939, bus: "socketcan:channel=can1", source_address: 0x13}
      #                                                # J1939 BJM1 (PGN 0xFDD6), any python-can bus;
      #                                                # dbc: FILE overrides drivers/j1939_joystick.dbc
      # source: {kind: zenoh, max_msgs_per_s: 1000}  # grc/<node>/<axis>/reference: a number in
      #                                                # [-1, 1] or {"value": v}; needs telemetry.zenoh
      # source: {kind: file, path: session.jsonl}    # replay a recorded session (relative to this file)
      axis: 1                   # stick axis (js/evdev/file index; j1939: x or y; zenoh: 0)
      invert: true              # forward on the stick = positive speed
      dead_band: 0.05           # fraction of stroke around neutral that commands nothing
      expo: 0.3                 # 0..1: finer control near neutral, same full-scale speed
      # v_max: 150.0            # speed at full stroke (default: the profile's reference.limits.v_max)
      # a_max: 100.0            # acceleration bound (default: reference.limits.a_max)
      deadman_ms: 200           # no fresh input this long (or error/not-available codes, or
                                # the enable button released) -> reference ramps to zero
      enable_button: 0          # button that must be held; "none" for no enable button
      rearm_at_neutral: true    # after a deadman, move again only once the stick was at neutral

telemetry:
  zenoh:                      # or {config: /etc/grc-hil/zenoh.json5} (tools/zenoh/*.json5)
    mode: peer                # peer | client | router; multicast scouting and gossip are off
    listen: [tcp/127.0.0.1:7447]
    connect: []               # e.g. [tcp/10.0.0.1:7447] to reach a router
    # `grc-hil top --connect tcp/127.0.0.1:7447` watches it; grc/<node>/status answers queries
    status: full              # full | dashboard: only node, state, faults, each axis's state and fault
    # A plant network: {config: /etc/grc-hil/zenoh.json5, status: dashboard} with the client
    # config of tools/zenoh/secure/ (mutual TLS, user/password, the router's ACL)
  foxglove:                   # live view, optional extra: pip install 'grc-hil[foxglove]'
    enabled: false            # true: a Foxglove WebSocket server with the MCAP channels
    host: 127.0.0.1           # keep it on loopback; reach it through an SSH tunnel
    port: 8765                # 0: any free port (the log line names it)

logging:
  mcap: /var/log/grc-hil      # a directory: one MCAP file per run (writable under the unit)
  rotate_mb: 512             # start a new segment after this many MB ...
  # rotate_s: 3600            # ... or after this many seconds
  fsync: chunk                # chunk: fsync every completed chunk (a SIGKILL loses at most the
                              # chunk in flight; `grc-hil recover FILE`) | interval | none
  max_total_mb: 20000         # retention: the directory's *.mcap files stay under 20 GB ...
  max_age_days: 30            # ... and under 30 days old; the oldest go first (at start, then
                              # every minute), never the segment being written
  # A full disk or an unwritable directory degrades logging (event mcap.*, counters in the
  # status reply), never the loop.
