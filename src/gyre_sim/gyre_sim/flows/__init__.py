"""Flows the robots navigate in, behind one interface (gyre_sim.flows.base.Flow): the paper's
double gyre in closed form, a gridded flow read from a CF NetCDF or Zarr file, and the
turbulence generator that writes such files. Flows in closed form are chosen by name
(FLOWS; register_flow adds one), flows from data by their file's path."""
from __future__ import annotations

from gyre_sim.flows.base import Flow, FlowFields
from gyre_sim.flows.double_gyre import DoubleGyre

__all__ = ['FLOWS', 'DoubleGyre', 'Flow', 'FlowFields', 'load_flow', 'register_flow',
           'unregister_flow']

FLOWS: dict[str, type[Flow]] = {DoubleGyre.name: DoubleGyre}
"""Flows in closed form by name (a preset draws parameters for one of them)."""


def register_flow(cls: type[Flow]) -> type[Flow]:
    """Make a Flow subclass (constructible without arguments) choosable by its name."""
    if cls.name in FLOWS:
        raise ValueError(f'flow {cls.name!r} is registered already')
    FLOWS[cls.name] = cls
    return cls


def unregister_flow(name: str) -> None:
    if name == DoubleGyre.name:
        raise ValueError('the double gyre cannot be unregistered')
    FLOWS.pop(name, None)


def load_flow(spec: str, **options) -> Flow:
    """A registered flow's name ('double_gyre'), or the path of a gridded flow file (options:
    GriddedFlow's)."""
    if spec in FLOWS:
        return FLOWS[spec]()
    from gyre_sim.flows.gridded import GriddedFlow  # noqa: PLC0415 - xarray only then
    return GriddedFlow(spec, **options)
