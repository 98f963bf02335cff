"""The offline tools: work on runs and recordings rather than on a live vehicle.

batch and sweep fly many simulated runs into tables, estimate re-runs the estimator over a recording, report
reproduces the paper's figures and tables, recording writes, reads, replays and exports MCAP logs.
"""
