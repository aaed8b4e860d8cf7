# Pneumatic proportional valve (CiA 402 device profile state machine) as an EtherCAT slave.
# Layout rules as in cia402_drive.yaml. valve: 0..10 V set-point, 5 V = spool centred,
# ports closed (the safe output).
name: cia402_pneumatic_valve
device_kinds: [pneumatic_valve]
logical_address: 0x00010000
expected_wkc: 3
mode_of_operation: -2
outputs:
  - {object: 0x6040, name: controlword, type: u16}
  - {object: 0x6060, name: modes_of_operation, type: i8}
  - {object: 0x2100, signal: valve, type: i16, scale: 1.0e-3, unit: V, min: 0, max: 10, safe: 5.0}
inputs:
  - {object: 0x6041, name: statusword, type: u16}
  - {object: 0x6061, name: modes_of_operation_display, type: i8}
  - {object: 0x603F, name: error_code, type: u16}
  - {object: 0x6064, signal: position, type: i32, scale: 1.0e-7, unit: m, multiturn: true}   # wraps like an encoder count; the master unwraps
  - {object: 0x606C, signal: velocity, type: i32, scale: 1.0e-6, unit: m/s}
  - {object: 0x2120, signal: acceleration, type: i32, scale: 1.0e-5, unit: m/s2}
  - {object: 0x2110, signal: p_a, type: i32, scale: 1.0, unit: Pa}
  - {object: 0x2111, signal: p_b, type: i32, scale: 1.0, unit: Pa}
  - {object: 0x2113, signal: spool, type: i32, scale: 1.0e-9, unit: m}
