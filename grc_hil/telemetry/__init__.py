"""Telemetry off the loop's time: record schemas and encoding, the Zenoh publisher and
status queryable, the MCAP logger, the Foxglove live view. Everything here consumes what
the runtime hands off; nothing here can block a cycle."""
