# CiA 402 servo drive (electric: universal motor or PMSM) as an EtherCAT slave.
#
# One LRW datagram per cycle covers the whole process image at `logical_address`:
# the outputs (RxPDO 0x1600, master -> drive) first, the inputs (TxPDO 0x1A00,
# drive -> master) right after them. Little-endian, packed, in the order listed.
# physical value = raw * scale + offset. For integer inputs the most negative raw value
# (signed) or the all-ones value (unsigned) means "not available" and is never taken as
# a value. `min`/`max` bound what the drive applies (commands) or what the master
# accepts (sensors); the default is the representable range without that code.
# `signal:` entries carry canonical signal names; `name:` entries are CiA 402 objects.
name: cia402_drive
device_kinds: [electric_drive]
logical_address: 0x00010000
expected_wkc: 3          # one slave that reads and writes the LRW: 1 + 2
mode_of_operation: -1    # manufacturer-specific mode: direct voltage set-points (0x2001..0x2003)
outputs:
  - {object: 0x6040, name: controlword, type: u16}
  - {object: 0x6060, name: modes_of_operation, type: i8}
  - {object: 0x6071, name: target_torque, type: i16}        # per mille of rated torque; unused in mode -1
  - {object: 0x2001, signal: u_d, type: i32, scale: 1.0e-4, unit: V, min: -1000, max: 1000}
  - {object: 0x2002, signal: u_q, type: i32, scale: 1.0e-4, unit: V, min: -1000, max: 1000}
  - {object: 0x2003, signal: voltage, type: i32, scale: 1.0e-4, unit: V, min: -1000, max: 1000}
  - {object: 0x2004, signal: i_q_ref, type: i32, scale: 1.0e-4, unit: A, min: -1000, max: 1000}   # a drive closing its current loops
  - {object: 0x2005, signal: i_d_ref, type: i32, scale: 1.0e-4, unit: A, min: -1000, max: 1000}
inputs:
  - {object: 0x6041, name: statusword, type: u16}
  - {object: 0x6061, name: modes_of_operation_display, type: i8}
  - {object: 0x603F, name: error_code, type: u16}
  - {object: 0x6064, signal: position, type: i32, scale: 1.0e-7, unit: m, multiturn: true}   # 0.1 um (or urad) per increment; wraps like an encoder count, the master unwraps
  - {object: 0x606C, signal: velocity, type: i32, scale: 1.0e-6, unit: m/s}   # 1 increment = 1 um/s
  - {object: 0x6077, signal: torque, type: i16, scale: 0.1, unit: N.m}        # per mille of rated torque 100 N.m
  - {object: 0x2010, signal: i_a, type: i32, scale: 1.0e-4, unit: A}
  - {object: 0x2011, signal: i_b, type: i32, scale: 1.0e-4, unit: A}
  - {object: 0x2012, signal: i_c, type: i32, scale: 1.0e-4, unit: A}
  - {object: 0x2013, signal: theta_e, type: u16, scale: 1.0e-4, unit: rad, min: 0, max: 6.2832, period: 6.283185307179586}
  - {object: 0x2014, signal: i_d, type: i32, scale: 1.0e-4, unit: A}
  - {object: 0x2015, signal: i_q, type: i32, scale: 1.0e-4, unit: A}
  - {object: 0x2016, signal: current, type: i32, scale: 1.0e-4, unit: A}
