"""gyre_agent: observation builders, policies (TD3 actor checkpoints) and classical controllers.

Importable on a robot without the simulator: nothing here imports gyre_sim.
"""
