"""The gain-tuning task as reinforcement-learning environments: the vector environment, domain
randomisation and the reward registry.

Deliberately empty of imports: import the submodules you need.
"""
