"""An EtherCAT slave in Python on raw Ethernet, for an unmodified master (SOEM) to scan,
configure and run: the slave controller (:mod:`.esc`: registers, datagrams, AL state
machine, SII EEPROM, FMMUs and sync managers, DC, watchdog), the CoE mailbox (:mod:`.coe`)
over an object dictionary (:mod:`.od`), a CiA 402 drive behind it (:mod:`.drive`), the
segment of slaves on one interface (:mod:`.segment`), and the SII image (:mod:`.sii`) and ESI
file (:mod:`.esi`) generated from the device description (:mod:`.device`,
``drivers/esc.yaml``)."""
