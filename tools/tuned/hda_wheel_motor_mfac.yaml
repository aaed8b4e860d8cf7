# grc-hil tune hda_wheel_motor --controller mfac --budget 120 --seed 1
# search: seed 1, 117 evaluations of budget 120, on built-in velocity program (24 s, see grc_hil/tune.py) (25 s)
# cost J = RMS(e)/y_ref + 0.0001·RMS(command rate/span): 0.0459 (start 0.07182); y_ref = 108
controllers:
  mfac: {phi0: 0.001816, eta: 0.02174, rho: 0.01, decimation: 1, lam: 7.393e-09, mu: 0.5274}
