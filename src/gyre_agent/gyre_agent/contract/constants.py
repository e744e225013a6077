"""Numbers every part of gyre must agree on (docs/design.md, Physics and Observations)."""
from __future__ import annotations

CONTRACT_VERSION = 1
"""Version of the topic contract, carried in every episode message."""
U_MAX = 0.2
"""Saturation of each command component (m/s)."""
DT = 0.1
"""Control step (s)."""
HORIZON = 800
"""Control steps per episode (T = 80 s)."""
DOMAIN_X = 2.0
DOMAIN_Y = 1.0
"""The domain (0, DOMAIN_X) x (0, DOMAIN_Y) in m."""
SUCCESS_HITS = 100
"""An episode succeeds when more than this many of its steps earned the bonus."""
NS_PER_S = 1_000_000_000
MAX_MEMORY = 800
"""The longest memory M a history kind may keep: one episode's readings."""
MAX_HIDDEN = 4096
"""The widest hidden layer of an actor or critic (a checkpoint declaring more is refused
before anything is allocated)."""
MAX_LAYERS = 8
"""The most hidden layers a checkpoint's actor may declare."""
BUSY_POLL = 0.002
"""Default wall seconds a node of a lockstep loop polls for the answer to what it published
before sleeping (the nodes' busy_poll parameter; docs/performance.md)."""
