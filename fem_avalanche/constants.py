"""Values more than one module starts from."""

H0 = 2.285  # the deposit of the paper's Fig. 3 run (units of grain size)
LINE_X_MIN = -120.0  # a soliton line's rear end, front at 0, before it is lengthened to fit the tail
DEAD_A = 1e-2  # an avalanche whose largest A falls below this has stopped (A -> 0)
