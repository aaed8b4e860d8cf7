"""The runtime: the one cyclic executive (read → update → write → publish, `loop.py`), its
axes (`axis.py`), clocks, the safety supervisor, timing statistics, real-time settings,
sd_notify and the loop's non-blocking hand-off to telemetry (`handoff.py`).

`grc-hil run` drives it on the monotonic clock; `sim`, `reproduce`, `tune` and `bench`
drive the same loop under a fake clock."""
