"""Analysis: flight metrics (RMSE, eq 26 bin counts), figures, linearisation.

No imports here: ``quadgen.analysis.figures`` pulls in matplotlib, ``metrics`` only numpy.
"""
