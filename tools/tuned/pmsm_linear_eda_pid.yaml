# grc-hil tune pmsm_linear_eda --controller pid --budget 120 --seed 1
# search: seed 1, 120 evaluations of budget 120, on built-in via-point quintic (60 % out, hold, back to 20 %, hold; see grc_hil/tune.py) (7.8 s)
# cost J = RMS(e)/y_ref + 0.0001·RMS(command rate/span): 0.008451 (start 0.6649); y_ref = 5.904
controllers:
  pid: {n: 10.0, k: 5.547, ti: 0.01231, td: 0.0128, b: 0.8472, aux_k: 23.36, aux_ti: 0.004202}
