"""Files the tools write and the user input they read: atomic writers, output checks, strict JSON.

Every file quadgen writes for a user (checkpoints, gains, time series, figures, configs, JSON)
goes through :mod:`quadgen.io.atomic`; every command checks its outputs with
:mod:`quadgen.io.outputs` before its long work starts.
"""
