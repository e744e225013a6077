"""`gyre viz` (recordings into rerun) and `gyre bag repair` (a killed recording into a
complete standard bag)."""
from __future__ import annotations

import os

from gyre_trainer.cli.common import CliError, HelpFormatter, int_between, output_file


def cmd_viz(args) -> int:
    """Replay recorded bag(s) into a rerun recording (no ROS graph needed)."""
    from gyre_sim.viz import VizConfig, open_recording
    from gyre_trainer.data.mcap import BagError
    from gyre_trainer.experiments.rerun_export import log_bag
    output_file(args.out, '--out', '.rrd')
    if os.path.exists(args.out) and not args.force:
        raise CliError(f'{args.out} exists; pass --force to overwrite it')
    tmp = args.out + '.partial.rrd'
    rec = open_recording('gyre', 'save', tmp)
    try:
        steps = log_bag(rec, args.bags, args.namespace,
                        VizConfig(field_nx=args.field_nx, flow=args.flow))
    except (BagError, FileNotFoundError, ValueError) as e:
        rec.disconnect()
        os.unlink(tmp)
        raise CliError(str(e)) from None
    rec.flush()
    rec.disconnect()
    os.replace(tmp, args.out)
    for ns, n in steps.items():
        print(f'# {ns}: {n} steps')
    print(f'# wrote {args.out}; open it with: rerun {args.out}')
    return 0


def cmd_bag(args) -> int:
    from gyre_trainer.data.mcap import BagError
    from gyre_trainer.data.repair import repair_bag
    try:
        report = repair_bag(args.bag, args.out)
    except (BagError, FileNotFoundError) as e:
        raise CliError(str(e)) from None
    for w in report['warnings']:
        print(f'# {w}')
    print(f"# wrote {args.out}: {report['messages']} messages on {len(report['topics'])} "
          'topics, a complete rosbag2 directory (metadata.yaml + MCAP)')
    return 0


def add_parsers(sub) -> None:
    bag = sub.add_parser('bag', help='recordings: repair a bag a killed recorder left',
                         formatter_class=HelpFormatter)
    bag.add_argument('action', choices=['repair'])
    bag.add_argument('bag', help='the bag directory (or .mcap file) to repair')
    bag.add_argument('--out', required=True, help='the new bag directory to write')
    bag.set_defaults(func=cmd_bag)

    v = sub.add_parser('viz', help='replay recorded bags into a rerun .rrd',
                       formatter_class=HelpFormatter)
    v.add_argument('bags', nargs='+', help='rosbag2 directories or .mcap files')
    v.add_argument('--out', required=True, help='the .rrd file to write')
    v.add_argument('--namespace', action='append',
                   help='robot namespace to draw (repeatable; default: all in the bag)')
    v.add_argument('--field-nx', type=int_between(2, 2000), default=120,
                   help='columns of the field image')
    v.add_argument('--flow', default='double_gyre',
                   help='the flow file the recording ran in (its field is drawn when its '
                   'content hash is the one the episodes name)')
    v.add_argument('--force', action='store_true', help='overwrite --out')
    v.set_defaults(func=cmd_viz)
