# grc-hil tune hda_wheel_motor --controller pid --budget 120 --seed 1
# search: seed 1, 91 evaluations of budget 120, on built-in velocity program (24 s, see grc_hil/tune.py) (25 s)
# cost J = RMS(e)/y_ref + 0.0001·RMS(command rate/span): 0.03173 (start 0.03173); y_ref = 108
controllers:
  pid: {k: 1.0, ti: 1.0, td: 0.0, n: 10.0, b: 1.0, c: 0.0, tt: null, anti_windup: true,
    direction: 1}
