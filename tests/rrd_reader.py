"""Reading .rrd files back with rerun's own reader (test helpers: entity paths, the blueprint's
map views, one component's rows)."""
from __future__ import annotations

import numpy as np

from gyre_sim.viz import SIM_TIME


def entity_paths(path: str) -> set[str]:
    """Entity paths in an .rrd (rerun's own reader; without the leading '/')."""
    from rerun.chunk import RrdReader  # noqa: PLC0415
    return {c.entity_path.lstrip('/') for c in RrdReader(path).stream()}


def blueprint_map_views(path: str) -> list[str]:
    """The origins of the map views in an .rrd's blueprint (rerun's own reader), sorted."""
    from rerun.chunk import RrdReader  # noqa: PLC0415
    reader = RrdReader(path)
    origins = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if 'ViewBlueprint:class_identifier' not in batch.schema.names:
                continue
            kinds = batch.column('ViewBlueprint:class_identifier').to_pylist()
            where = batch.column('ViewBlueprint:space_origin').to_pylist()
            origins += [o[0] for k, o in zip(kinds, where)
                        if k == ['2D'] and o and not o[0].endswith('colour_bar')]
    return sorted(set(origins))


def read_entity(path: str, entity: str, component: str) -> tuple[np.ndarray, list]:
    """The rows of one component of one entity on the sim_time timeline, in time order:
    (stamps in ns, values), e.g. read_entity(p, 'episode_0000/map/robot/position',
    'Points2D:positions'). Static rows are not included."""
    from rerun.chunk import RrdReader  # noqa: PLC0415
    want = '/' + entity.strip('/')
    times: list[np.ndarray] = []
    values: list = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != want or SIM_TIME not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        t = batch.column(SIM_TIME).cast('int64').to_numpy()
        v = batch.column(component).to_pylist()
        keep = [i for i, x in enumerate(v) if x is not None]
        times.append(t[keep])
        values += [v[i] for i in keep]
    if not times:
        return np.zeros(0, dtype=np.int64), []
    t = np.concatenate(times)
    order = np.argsort(t, kind='stable')
    return t[order], [values[i] for i in order]
