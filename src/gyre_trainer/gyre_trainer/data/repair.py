"""Repair a recording cut short (a recorder killed with SIGKILL: no MCAP footer, no
metadata.yaml) into a complete, standard rosbag2 directory that any reader opens (rosbags,
ros2 bag, rerun): every complete record is copied, with its log time, into a new bag."""
from __future__ import annotations

import collections
import pathlib
import warnings

from gyre_trainer.data.mcap import (BagError, bag_files, offered_qos, open_writer, read_mcap,
                                    typestore)


def repair_bag(src: str | pathlib.Path, out: str | pathlib.Path) -> dict:
    """Copy the readable messages of bag `src` (a bag directory or .mcap files) into a new
    bag directory `out`. Returns what was copied and what the reader warned about; raises
    BagError for a corrupt recording (nothing is written then) or an existing `out`."""
    out = pathlib.Path(out)
    if out.exists():
        raise BagError(f'{out} exists; the repaired bag goes to a new folder')
    files = bag_files([src])
    counts: collections.Counter[str] = collections.Counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        messages = [m for f in files for m in read_mcap(f)]
    ts = typestore()
    writer = open_writer(out)
    try:
        connections = {}
        for m in messages:
            key = (m.topic, m.msgtype)
            if key not in connections:
                connections[key] = writer.add_connection(
                    m.topic, m.msgtype, typestore=ts, offered_qos_profiles=offered_qos(m.topic))
            writer.write(connections[key], m.log_ns, m.data)
            counts[m.topic] += 1
    finally:
        writer.close()
    return {'messages': sum(counts.values()), 'topics': dict(sorted(counts.items())),
            'files': [str(f) for f in files], 'warnings': [str(w.message) for w in caught]}
