# The emulated EtherCAT slaves (ESC, ETG.1000) and what their SII EEPROM (ETG.2010), object
# dictionary (ETG.1000.6 CoE, CiA 402) and ESI file (ETG.2000, drivers/grc_hil_esi.xml) say.
#
# One description per device kind of drivers/devices.yaml; its process image
# (drivers/cia402_*.yaml) is the default PDO mapping (RxPDO 0x1600 on SM2, TxPDO 0x1A00 on
# SM3) and gives the objects their types and scaling. `objects:` adds the CiA 402 objects a
# drive has besides the mapped ones. Regenerate the ESI after an edit:
#   python -m grc_hil.bus.esc.esi --write
vendor:
  id: 0x47524348          # "GRCH": not an ETG-assigned vendor id; a placeholder for emulated devices
  name: grc-hil
esc:                      # ESC information registers 0x0000-0x0008
  type: 0xE0              # register 0x0000 (not a Beckhoff ASIC id)
  revision: 1
  build: 1
  fmmus: 8
  syncmanagers: 8
  ram_kib: 8
  features: 0x000C        # 0x0008: distributed clocks, 64-bit system time
  pdi_control: 0x05       # SII word 0 -> register 0x0140 (SPI slave)
mailbox:                  # SM0 (master -> slave) and SM1 (slave -> master)
  out: {start: 0x1000, size: 128}
  in: {start: 0x1080, size: 128}
process_data:             # SM2 (outputs, RxPDO) and SM3 (inputs, TxPDO) start addresses
  outputs: 0x1100
  inputs: 0x1400
watchdog:                 # reset values of 0x0400 and 0x0420: 100 us ticks, 100 ms
  divider: 0x09C2
  process_data: 1000
devices:
  electric_drive:
    product_code: 0x00000402
    revision: 0x00010000
    name: GRC-HIL CiA 402 servo drive
    group: Drives
    device_type: 0x00020192      # 0x1000: CiA 402, servo drive
  hydraulic_valve:
    product_code: 0x00000412
    revision: 0x00010000
    name: GRC-HIL CiA 402 hydraulic valve
    group: Drives
    device_type: 0x00020192
  pneumatic_valve:
    product_code: 0x00000422
    revision: 0x00010000
    name: GRC-HIL CiA 402 pneumatic valve
    group: Drives
    device_type: 0x00020192
# CiA 402 objects every device has (added where its image does not map them already)
objects:
  - {object: 0x603F, name: error_code, type: u16, access: ro, pdo: tx}
  - {object: 0x6040, name: controlword, type: u16, access: rw, pdo: rx}
  - {object: 0x6041, name: statusword, type: u16, access: ro, pdo: tx}
  - {object: 0x6060, name: modes_of_operation, type: i8, access: rw, pdo: rx}
  - {object: 0x6061, name: modes_of_operation_display, type: i8, access: ro, pdo: tx}
  - {object: 0x6064, name: position_actual_value, type: i32, access: ro, pdo: tx}
  - {object: 0x606C, name: velocity_actual_value, type: i32, access: ro, pdo: tx}
  - {object: 0x6071, name: target_torque, type: i16, access: rw, pdo: rx}
  - {object: 0x6077, name: torque_actual_value, type: i16, access: ro, pdo: tx}
  - {object: 0x607A, name: target_position, type: i32, access: rw, pdo: rx}
  - {object: 0x60FF, name: target_velocity, type: i32, access: rw, pdo: rx}
