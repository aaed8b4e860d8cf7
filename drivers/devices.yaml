# Device kinds and the driver files that describe them on each bus.
# `grc_hil.bus.open_bus(spec, kind)` looks the kind (or one of its aliases) up here:
#   CAN buses use `dbc`, ecat-udp and pysoem use `image`.
electric_drive:
  aliases: [electric, eda, pmsm, pmsm_linear, pmsm_rotary, universal_motor]
  dbc: electric_drive.dbc
  dbc_fd: electric_drive_fd.dbc
  image: cia402_drive.yaml
hydraulic_valve:
  aliases: [hydraulic, hda, hda_cylinder, hda_motor_valve]
  dbc: hydraulic_valve.dbc
  image: cia402_valve.yaml
pneumatic_valve:
  aliases: [pneumatic, pda, pda_valve]
  dbc: pneumatic_valve.dbc
  image: cia402_pneumatic_valve.yaml
joystick:
  aliases: [j1939_joystick]
  dbc: j1939_joystick.dbc
