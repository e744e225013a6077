"""gyre_sim: double-gyre flow model, robot dynamics, episodes and gymnasium environments."""
from gyre_sim.env import register

register()
