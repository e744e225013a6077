"""The contract that every part of gyre agrees on, in one place (docs/design.md): the topic
table (contract.topics), the sensor and observation-kind tables (contract.sensors), the
shared constants (contract.constants), EpisodeInfo and the contract version
(contract.episode), the CDR codec (contract.codec) and the reading assembler
(contract.assembler). Pure Python: no rclpy, so the robot, the simulator, the trainer and
the tests import it alike; base_node turns its QoS specs into rclpy profiles.
"""
from gyre_agent.contract.constants import (CONTRACT_VERSION, DOMAIN_X, DOMAIN_Y, DT, HORIZON,
                                           NS_PER_S, SUCCESS_HITS, U_MAX)
from gyre_agent.contract.episode import EpisodeInfo
from gyre_agent.contract.readings import Readings

__all__ = ['CONTRACT_VERSION', 'DOMAIN_X', 'DOMAIN_Y', 'DT', 'HORIZON', 'NS_PER_S',
           'SUCCESS_HITS', 'U_MAX', 'EpisodeInfo', 'Readings']
