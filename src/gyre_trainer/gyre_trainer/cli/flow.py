"""`gyre flow generate` (forced 2D turbulence to a CF NetCDF file) and `gyre flow check` (what
gyre reads from a flow file, or why it cannot)."""
from __future__ import annotations

import json

from gyre_trainer.cli.common import (FLOW_HELP, CliError, HelpFormatter, float_at_least,
                                     int_at_least, load_flow_arg, output_file)


def cmd_generate(args) -> int:
    from gyre_sim.flows.turbulence import TurbulenceConfig, generate
    output_file(args.out, 'OUT', '.nc')
    try:
        cfg = TurbulenceConfig(nx=args.nx, viscosity=args.viscosity, drag=args.drag,
                               forcing=args.forcing, forcing_wavenumber=args.wavenumber,
                               seed=args.seed)
    except ValueError as e:
        raise CliError(str(e)) from None
    try:
        info = generate(args.out, cfg, spin_up=args.spin_up, duration=args.duration,
                        frame_dt=args.frame_dt, rms_speed=args.rms_speed)
    except ValueError as e:
        raise CliError(str(e)) from None
    print(json.dumps(info, indent=2))
    return 0


def cmd_check(args) -> int:
    f = load_flow_arg(args.file, 'FILE')
    x0, x1, y0, y1 = f.domain
    print(json.dumps({'flow': f.flow_id, 'content_hash': f.content_hash,
                      'domain_m': [x0, x1, y0, y1], 'rms_speed_m_s': f.characteristic_speed,
                      'parameters': list(f.param_names), **f.describe()}, indent=2))
    return 0


def add_parsers(sub) -> None:
    fl = sub.add_parser('flow', help='flows other than the double gyre: generate, check',
                        formatter_class=HelpFormatter)
    fsub = fl.add_subparsers(dest='flow_cmd', required=True)
    g = fsub.add_parser('generate', formatter_class=HelpFormatter,
                        help='forced 2D turbulence (pseudo-spectral Navier-Stokes) on the '
                        '2 x 1 m domain, scaled to the double gyre\'s RMS speed, as CF NetCDF')
    g.add_argument('out', help='the .nc file to write')
    g.add_argument('--nx', type=int_at_least(8), default=256, help='grid points along x '
                   '(y: nx / 2)')
    g.add_argument('--duration', type=float_at_least(0, strict=True), default=120.0,
                   help='seconds of flow recorded (scaled; an episode is 80 s)')
    g.add_argument('--frame-dt', type=float_at_least(0, strict=True), default=0.5,
                   help='seconds between snapshots (scaled)')
    g.add_argument('--spin-up', type=float_at_least(0), default=50.0,
                   help='model seconds run before the first snapshot')
    g.add_argument('--viscosity', type=float_at_least(0, strict=True), default=2e-4)
    g.add_argument('--drag', type=float_at_least(0), default=0.1, help='linear drag (1/s)')
    g.add_argument('--forcing', type=float_at_least(0, strict=True), default=2.0,
                   help='forcing amplitude')
    g.add_argument('--wavenumber', type=int_at_least(1), default=4,
                   help='forcing cycles across the box\'s height')
    g.add_argument('--rms-speed', type=float_at_least(0, strict=True), default=0.2236,
                   help='RMS speed (m/s) the field is scaled to (default: the double gyre\'s '
                   'under preset paper; 2x: a flow twice as strong)')
    g.add_argument('--seed', type=int_at_least(0), default=0, help='seed of the initial field')
    g.set_defaults(func=cmd_generate)
    c = fsub.add_parser('check', formatter_class=HelpFormatter,
                        help='read a flow file as gyre would: its domain, speed, identity, or '
                        'the reason it is refused')
    c.add_argument('file', help=FLOW_HELP)
    c.set_defaults(func=cmd_check)
