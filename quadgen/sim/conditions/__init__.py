"""The conditions a flight meets: disturbance scenarios (docs/spec.md section 7), plant and gain files,
and the user's inputs checked against the plausible envelope.

Deliberately empty of imports: import the submodules you need.
"""
