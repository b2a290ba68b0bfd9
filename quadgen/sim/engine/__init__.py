"""The batched flight and its backends: N vehicles on the generated registry (numpy, CasADi or the host
C flight loop), episodes flown and logged, divergence detected.

Deliberately empty of imports: import the submodules you need.
"""
