# grc-hil tune hda_wheel_motor --controller bsmc --budget 120 --seed 1
# search: seed 1, 120 evaluations of budget 120, on built-in velocity program (24 s, see grc_hil/tune.py) (25 s)
# cost J = RMS(e)/y_ref + 0.0001·RMS(command rate/span): 0.04621 (start 0.1034); y_ref = 108
controllers:
  bsmc:
    c: 150.6
    c_ratio: 2.326
    tau_f: 0.005449
    tde: true
    g: [0.06568, 0.09424, 500.0]
    phi: 1.114
    eta: 75.41
