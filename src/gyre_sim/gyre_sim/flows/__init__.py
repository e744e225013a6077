"""Flows the robots navigate in, behind one interface (gyre_sim.flows.base.Flow): the paper's
double gyre in closed form, a gridded flow read from a CF NetCDF or Zarr file, and the
turbulence generator that writes such files."""
from gyre_sim.flows.base import Flow, FlowFields
from gyre_sim.flows.double_gyre import DoubleGyre

__all__ = ['DoubleGyre', 'Flow', 'FlowFields', 'load_flow']


def load_flow(spec: str, **options) -> Flow:
    """'double_gyre', or the path of a gridded flow file (options: GriddedFlow's)."""
    if spec == 'double_gyre':
        return DoubleGyre()
    from gyre_sim.flows.gridded import GriddedFlow  # noqa: PLC0415 - xarray only then
    return GriddedFlow(spec, **options)
