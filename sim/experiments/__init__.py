"""The experiments of the paper on the simulated robot, in one home.

identification: the open-loop identification experiments of Fig. 3 on the 2-DoF holder; openloop: constant-u
runs and the angle-of-attack sweep of Fig. 1; scenarios: the closed-loop experiments (Fig. 2, 7, 10-15) as
named, runnable plans on the full vehicle.
"""
