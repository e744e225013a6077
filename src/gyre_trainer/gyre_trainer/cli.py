"""The `gyre` command: train, eval, bench, demo."""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import sys
import time

from gyre_agent.observations import KINDS, ObservationSpec
from gyre_trainer.closed_loop import ClosedLoopError


DEMO_CKPT = 'checkpoints/velhist.pt'


def _command_line() -> str:
    return 'gyre ' + ' '.join(shlex.quote(a) for a in sys.argv[1:])


def _fail(msg: str) -> 'SystemExit':
    print(f'gyre: error: {msg}', file=sys.stderr)
    return SystemExit(2)


# ----------------------------------------------------------------------------- eval
def distinct_labels(paths: list[str]) -> list[str]:
    """The shortest trailing parts of the paths that tell them apart: run/a/best.pt and
    run/b/best.pt -> a/best.pt, b/best.pt (the same path twice keeps its full form)."""
    parts = [os.path.normpath(p).split(os.sep) for p in paths]
    for n in range(1, max((len(q) for q in parts), default=1) + 1):
        labels = [os.path.join(*q[-n:]) for q in parts]
        if len(set(labels)) == len(labels):
            return labels
    return [os.path.normpath(p) for p in paths]


def _load_actors(args) -> list:
    from gyre_agent.controllers import make_controller
    from gyre_agent.policy import Policy
    actors = []
    for path, label in zip(args.ckpt or [], distinct_labels(args.ckpt or [])):
        policy = Policy.load(path)
        policy.name = label
        actors.append(policy)
    for name in args.controller or []:
        actors.append(make_controller(name))
    if not actors:
        raise _fail('eval needs --ckpt PATH or --controller NAME')
    return actors


def cmd_eval(args) -> int:
    from gyre_agent.policy import CheckpointError
    from gyre_trainer.evaluation import evaluate, format_table
    try:
        actors = _load_actors(args)
    except (CheckpointError, ValueError) as e:
        raise _fail(str(e)) from None
    where = 'held-out set' if args.seed is None else f'episodes seeded {args.seed}..'
    print(f'# {len(actors)} policies, {args.episodes} episodes of the {where}, '
          f'preset {args.preset}', flush=True)
    if args.rerun:
        _check_rrd_path(args.rerun)
        if args.rerun_episodes < 1:
            raise _fail(f'--rerun-episodes must be >= 1, got {args.rerun_episodes}')
    summaries, results = [], []
    for actor in actors:
        res = evaluate(actor, args.preset, args.episodes, args.seed,
                       name=getattr(actor, 'name', 'policy'), keep_trace=bool(args.rerun))
        summaries.append(res.summary())
        results.append(res)
    for s in summaries:
        s['preset'] = args.preset
        s['set'] = 'heldout:test' if args.seed is None else f'seed:{args.seed}'
    print(format_table(summaries))
    if args.store:
        if args.seed is not None:
            raise _fail('--store records held-out results only (leave out --seed)')
        from gyre_agent.policy import Policy
        for path, s in zip(args.ckpt or [], summaries):
            policy = Policy.load(path)
            policy.metadata['evaluation'] = {'heldout_test': s, 'command': _command_line()}
            policy.save(path)
            print(f'# stored the held-out result in {path}')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(summaries, f, indent=2)
            f.write('\n')
        print(f'# wrote {args.json}')
    if args.rerun:
        from gyre_sim.viz import open_recording
        from gyre_trainer.rerun_export import log_evaluations
        rec = open_recording('gyre_eval', 'save', args.rerun)
        names = log_evaluations(rec, results, args.preset, args.rerun_episodes)
        rec.flush()
        rec.disconnect()
        print(f'# wrote {args.rerun}: {min(args.rerun_episodes, args.episodes)} episodes x '
              f'{", ".join(names)}; open it with: rerun {args.rerun}')
    return 0


def _check_rrd_path(path: str) -> None:
    parent = os.path.dirname(os.path.abspath(path))
    if not path.endswith('.rrd'):
        raise _fail(f'rerun output {path}: the file name must end in .rrd')
    if not os.path.isdir(parent):
        raise _fail(f'rerun output {path}: directory {parent} does not exist')


# ----------------------------------------------------------------------------- plot
def cmd_plot(args) -> int:
    from gyre_agent.policy import CheckpointError
    from gyre_trainer import plots
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not args.out.endswith('.png'):
        raise _fail(f'plot output {args.out}: the file name must end in .png')
    if not os.path.isdir(out_dir):
        raise _fail(f'plot output {args.out}: directory {out_dir} does not exist')
    try:
        if args.figure == 'trajectory':
            from gyre_trainer.evaluation import evaluate
            actors = _load_actors(args)
            results = [evaluate(a, args.preset, args.episode + 1, args.seed,
                                name=getattr(a, 'name', 'policy'), keep_trace=True)
                       for a in actors]
            plots.plot_trajectories(args.out, results, args.episode, args.time)
        else:
            if not args.runs:
                raise _fail('plot curves needs run folders or metrics files')
            plots.plot_training_curves(args.out, plots.metrics_files(args.runs), args.window)
    except (CheckpointError, FileNotFoundError, ValueError) as e:
        raise _fail(str(e)) from None
    print(f'# wrote {args.out}')
    return 0


# ----------------------------------------------------------------------------- experiment
def cmd_experiment(args) -> int:
    from gyre_agent.policy import CheckpointError
    from gyre_trainer.experiment import Experiment, estimate_wall_time
    if args.estimate:
        e = estimate_wall_time(args.budget, args.preset, threads=args.threads, grid=args.grid)
        print(f"# budget {args.budget}: {e['agents']} agents; "
              f"{e['ms_per_batched_update']:.1f} ms per batched update "
              f"({e['ms_per_agent_update']:.2f} ms per agent), "
              f"{e['ms_per_env_step_all_agents']:.1f} ms per env step of all agents -> "
              f"about {e['training_hours']:.1f} h of training on this machine")
        return 0
    if args.out is None:
        raise _fail('--out is required (the results folder, e.g. results/cpu-paper)')
    try:
        exp = Experiment(args.budget, args.out, args.preset, _command_line(), args.threads,
                         grid=args.grid, train_from=args.train_from)
        t0 = time.perf_counter()
        results = exp.run()
    except (CheckpointError, FileNotFoundError, ValueError) as e:
        raise _fail(str(e)) from None
    from gyre_trainer.report import results_table
    print(results_table(results))
    print(f'# {len(exp.agents)} agents; wall {time.perf_counter() - t0:.0f} s; report: '
          f'{exp.out / "report.md"}')
    return 0


# ----------------------------------------------------------------------------- viz
def cmd_viz(args) -> int:
    """Replay recorded bag(s) into a rerun recording (no ROS graph needed)."""
    from gyre_sim.viz import VizConfig, open_recording
    from gyre_trainer.bags import BagError
    from gyre_trainer.rerun_export import log_bag
    _check_rrd_path(args.out)
    if os.path.exists(args.out) and not args.force:
        raise _fail(f'{args.out} exists; pass --force to overwrite it')
    tmp = args.out + '.partial.rrd'
    rec = open_recording('gyre', 'save', tmp)
    try:
        steps = log_bag(rec, args.bags, args.namespace, VizConfig(field_nx=args.field_nx))
    except (BagError, FileNotFoundError, ValueError) as e:
        rec.disconnect()
        os.unlink(tmp)
        raise _fail(str(e)) from None
    rec.flush()
    rec.disconnect()
    os.replace(tmp, args.out)
    for ns, n in steps.items():
        print(f'# {ns}: {n} steps')
    print(f'# wrote {args.out}; open it with: rerun {args.out}')
    return 0


# ----------------------------------------------------------------------------- train
def _agents_from(args) -> list:
    from gyre_sim.episodes import get_preset
    from gyre_trainer.train import AgentSpec
    varied = get_preset(args.preset).varied
    agents = []
    for kind in args.observation:
        for memory in args.memory:
            for with_params in ([False, True] if args.with_params == 'both'
                                else [args.with_params == 'yes']):
                spec = ObservationSpec(kind, memory, with_params, varied)
                for seed in args.seeds:
                    a = AgentSpec(spec, seed)
                    if a not in agents:
                        agents.append(a)
    return agents


def cmd_train(args) -> int:
    from gyre_trainer.td3 import TD3Config
    from gyre_trainer.train import RunConfig, Trainer
    try:
        agents = _agents_from(args)
        cfg = TD3Config(hidden=args.hidden, episodes=args.episodes,
                        warmup_episodes=args.warmup_episodes, updates_per_step=args.utd,
                        envs_per_agent=args.envs_per_agent, bf16=args.bf16,
                        buffer_size=args.buffer_size, batch_size=args.batch_size)
        run = RunConfig(out=args.out, preset=args.preset, eval_every=args.eval_every,
                        eval_episodes=args.eval_episodes,
                        checkpoint_minutes=args.checkpoint_minutes,
                        save_buffer=not args.no_buffer_in_state, threads=args.threads,
                        progress=not args.no_progress)
        trainer = Trainer(agents, cfg, run, _command_line())
    except ValueError as e:
        raise _fail(str(e)) from None
    print(f'# training {len(agents)} agents: {", ".join(a.label for a in agents)}', flush=True)
    try:
        trainer.train(resume=args.resume)
    except (FileExistsError, FileNotFoundError, ValueError) as e:
        raise _fail(str(e)) from None
    print(f'# done: {trainer.round * cfg.envs_per_agent} episodes per agent in {args.out}')
    return 0


# ----------------------------------------------------------------------------- offline
def _spec_of(args) -> ObservationSpec:
    """The one observation spec of --observation/--memory/--with-params under --preset."""
    from gyre_sim.episodes import get_preset
    return ObservationSpec(args.observation, args.memory, args.with_params,
                           get_preset(args.preset).varied)


def cmd_train_offline(args) -> int:
    from gyre_trainer.bags import BagError
    from gyre_trainer.offline import load_transitions, train_offline
    from gyre_trainer.td3 import TD3Config
    try:
        spec = _spec_of(args)
        cfg = TD3Config(hidden=args.hidden, batch_size=args.batch_size,
                        bc_alpha=2.5 if args.algo == 'td3bc' else 0.0)
        data, report = load_transitions(args.bags, spec, args.namespace)
    except (BagError, ValueError) as e:
        raise _fail(str(e)) from None
    print(f'# {len(data)} transitions from {report["episodes_complete"]} episodes '
          f'({len(report["skipped"])} skipped); {args.algo}, {args.updates} updates', flush=True)
    policy = train_offline(data, cfg, args.updates, args.seed, args.preset,
                           {'command': _command_line(), 'bags': list(args.bags)})
    policy.save(args.out)
    print(f'# wrote {args.out}; evaluate with: gyre eval --ckpt {args.out}')
    return 0


def cmd_loop(args) -> int:
    from gyre_trainer.loop import LoopConfig, run_loop
    from gyre_trainer.td3 import TD3Config
    try:
        spec = _spec_of(args)
        cfg = LoopConfig(args.out, args.iterations, args.episodes_per_iteration, spec,
                         args.updates, args.noise_std, args.eval_episodes, args.seed,
                         args.preset)
    except ValueError as e:
        raise _fail(str(e)) from None
    run_loop(cfg, TD3Config(hidden=args.hidden, batch_size=args.batch_size))
    print(f'# per-iteration results in {args.out}/loop.json')
    return 0


# ----------------------------------------------------------------------------- bench
def cmd_bench(args) -> int:
    if args.what == 'env':
        from gyre_trainer.bench_env import bench_env
        bench_env(args.n or (1, 64, 1024, 8192), seconds=args.seconds)
    elif args.what == 'td3':
        from gyre_trainer.bench_td3 import bench_td3
        bench_td3(seconds=args.seconds, rounds=args.rounds or 5)
    elif args.what == 'ros':
        from gyre_trainer.bench_ros import bench_ros, bench_viz
        ckpt = args.ckpt if args.ckpt and os.path.exists(args.ckpt) else None
        if args.controller:
            ckpt = None
        rounds = args.rounds or (8 if args.viz else 2)
        if args.viz:
            bench_viz(ckpt, args.controller, args.episodes, rounds)
        else:
            bench_ros(ckpt, args.controller, args.episodes, rounds=rounds)
    elif args.what == 'bag':
        from gyre_trainer.bench_bag import bench_bag, recorder_headroom
        if args.rates and min(args.rates) <= 0:
            raise _fail(f'--rates must be positive steps/s, got {args.rates}')
        if not args.rates:
            bench_bag(args.episodes, rounds=args.rounds or 3)
        recorder_headroom(args.rates or (1000, 2000), episodes=min(args.episodes, 2))
    else:  # pragma: no cover - argparse restricts choices
        raise _fail(f'unknown benchmark {args.what!r}')
    return 0


# ----------------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    """sim_node + policy_node + viz_node as separate processes over DDS (lockstep), a few
    seeded episodes, per-episode results and a rerun recording; then the nodes are shut
    down with SIGINT."""
    from gyre_trainer.closed_loop import node_command, run_closed_loop
    if args.controller:
        policy_args, what = ['--controller', args.controller], args.controller
    elif os.path.exists(args.ckpt):
        policy_args, what = ['--ckpt', args.ckpt], args.ckpt
    elif args.ckpt == DEMO_CKPT:
        print(f'# {DEMO_CKPT} is not there yet: running flow_compensating instead')
        policy_args, what = ['--controller', 'flow_compensating'], 'flow_compensating'
    else:
        raise _fail(f'checkpoint {args.ckpt}: no such file')
    rrd = os.path.abspath(args.rerun)
    os.makedirs(os.path.dirname(rrd), exist_ok=True)
    _check_rrd_path(rrd)
    if os.path.exists(rrd):
        os.unlink(rrd)  # the demo's own output of an earlier run
    print(f'# ROS 2 closed loop: sim_node (lockstep, preset {args.preset}, seed {args.seed}) '
          f'+ policy_node ({what}) + viz_node (rerun), {args.episodes} episodes', flush=True)
    viz = node_command('gyre_sim.viz_node', params={'sink': 'save', 'target': rrd})
    t0 = time.perf_counter()
    rows = run_closed_loop(policy_args, args.episodes, args.seed,
                           sim_params={'preset': args.preset, 'wait_subscribers': 2},
                           workdir=args.workdir, extra=[viz])
    wall = time.perf_counter() - t0
    print(f"{'episode':>8}{'success':>9}{'hits':>6}{'return':>10}{'dist cost':>11}"
          f"{'ctrl cost':>11}")
    for r in rows:
        print(f"{r['episode']:>8}{str(r['success']):>9}{r['hits']:>6}{r['return']:>10.1f}"
              f"{r['distance_cost']:>11.1f}{r['control_cost']:>11.1f}")
    ok = sum(r['success'] for r in rows)
    print(f'# {ok}/{len(rows)} episodes succeeded; {len(rows) * 800} lockstep steps in '
          f'{wall:.1f} s including node start-up')
    if not os.path.exists(rrd):
        raise _fail(f'viz_node did not write {rrd} (logs in {args.workdir or "the temp dir"})')
    print(f'# rerun recording of these episodes: {rrd}\n#   open it with: rerun {rrd}  '
          f'(or: python -m rerun {rrd})')
    return 0


# ----------------------------------------------------------------------------- parser
def _seed_list(v: str) -> int:
    try:
        return int(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f'seed must be an integer, got {v!r}') from None


def build_parser() -> argparse.ArgumentParser:
    from gyre_sim.episodes import PRESETS
    p = argparse.ArgumentParser(prog='gyre', description='Flow-aware navigation in a double '
                                'gyre: train, evaluate, benchmark, demo.')
    sub = p.add_subparsers(dest='cmd', required=True)

    e = sub.add_parser('eval', help='evaluate checkpoints and controllers on fixed episodes')
    e.add_argument('--ckpt', action='append', help='policy checkpoint (repeatable)')
    e.add_argument('--controller', action='append',
                   help='straight | flow_compensating | oracle | random (repeatable)')
    e.add_argument('--episodes', type=int, default=1000)
    e.add_argument('--seed', type=int, default=None,
                   help='evaluate on episodes of envs seeded seed+i instead of the held-out set')
    e.add_argument('--preset', choices=sorted(PRESETS), default='paper')
    e.add_argument('--json', help='also write the summaries as JSON to this file')
    e.add_argument('--store', action='store_true',
                   help="write each checkpoint's held-out result into its metadata")
    e.add_argument('--rerun', metavar='OUT.rrd',
                   help='log the first episodes of every policy side by side to this file')
    e.add_argument('--rerun-episodes', type=int, default=4, help='episodes to log (--rerun)')
    e.set_defaults(func=cmd_eval)

    pl = sub.add_parser('plot', help='PNG figures: a trajectory over the vorticity field, '
                        'training curves')
    pl.add_argument('figure', choices=['trajectory', 'curves'])
    pl.add_argument('runs', nargs='*', help='curves: run folders, agent folders or metrics files')
    pl.add_argument('--ckpt', action='append', help='trajectory: policy checkpoint (repeatable)')
    pl.add_argument('--controller', action='append', help='trajectory: controller (repeatable)')
    pl.add_argument('--episode', type=int, default=0, help='trajectory: held-out episode index')
    pl.add_argument('--seed', type=int, default=None, help='trajectory: seeded episodes instead')
    pl.add_argument('--preset', choices=sorted(PRESETS), default='paper')
    pl.add_argument('--time', type=float, default=None,
                    help='trajectory: field snapshot time in s (default: the episode end)')
    pl.add_argument('--window', type=int, default=200, help='curves: smoothing window')
    pl.add_argument('--out', required=True, help='the .png file to write')
    pl.set_defaults(func=cmd_plot)

    x = sub.add_parser('experiment', help="the paper's agent grid, baselines, robustness, "
                       'report (resumable)')
    x.add_argument('grid', choices=['paper', 'blind'],
                   help='paper: the whole study (42 agents at 3 seeds); blind: its five blind '
                   'kinds (15)')
    x.add_argument('--budget', choices=['paper', 'cpu', 'smoke'], default='cpu')
    x.add_argument('--preset', choices=sorted(PRESETS), default='paper')
    x.add_argument('--out', help='results folder, e.g. results/cpu-paper (not needed with '
                   '--estimate)')
    x.add_argument('--threads', type=int, default=0, help='torch threads (0: default)')
    x.add_argument('--train-from', metavar='RUN_DIR',
                   help='take the trained agents from this gyre train folder instead of '
                   'training (copied into OUT/train)')
    x.add_argument('--estimate', action='store_true',
                   help='only measure a few updates and project the training wall time')
    x.set_defaults(func=cmd_experiment)

    v = sub.add_parser('viz', help='replay recorded bags into a rerun .rrd')
    v.add_argument('bags', nargs='+', help='rosbag2 directories or .mcap files')
    v.add_argument('--out', required=True, help='the .rrd file to write')
    v.add_argument('--namespace', action='append',
                   help='robot namespace to draw (repeatable; default: all in the bag)')
    v.add_argument('--field-nx', type=int, default=120, help='columns of the field image')
    v.add_argument('--force', action='store_true', help='overwrite --out')
    v.set_defaults(func=cmd_viz)

    t = sub.add_parser('train', help='train TD3 agents (all given combinations, one batch)')
    t.add_argument('--observation', nargs='+', choices=KINDS, default=['velocity_history'])
    t.add_argument('--memory', nargs='+', type=int, default=[10])
    t.add_argument('--with-params', nargs='?', const='yes', default='no',
                   choices=['yes', 'no', 'both'], help='append the global flow parameters')
    t.add_argument('--seeds', nargs='+', type=_seed_list, default=[1])
    t.add_argument('--episodes', type=int, default=TD3_DEFAULTS['episodes'])
    t.add_argument('--warmup-episodes', type=int, default=TD3_DEFAULTS['warmup_episodes'])
    t.add_argument('--utd', type=float, default=TD3_DEFAULTS['updates_per_step'],
                   help='gradient updates per collected env step (update-to-data ratio)')
    t.add_argument('--envs-per-agent', type=int, default=TD3_DEFAULTS['envs_per_agent'])
    t.add_argument('--batch-size', type=int, default=TD3_DEFAULTS['batch_size'])
    t.add_argument('--hidden', type=int, default=TD3_DEFAULTS['hidden'])
    t.add_argument('--buffer-size', type=int, default=TD3_DEFAULTS['buffer_size'])
    t.add_argument('--bf16', action='store_true',
                   help='run forwards and backwards on bf16 copies of the fp32 weights (AMX)')
    t.add_argument('--preset', choices=sorted(PRESETS), default='paper')
    t.add_argument('--eval-every', type=int, default=400, help='episodes (0: never)')
    t.add_argument('--eval-episodes', type=int, default=200)
    t.add_argument('--checkpoint-minutes', type=float, default=10.0)
    t.add_argument('--no-buffer-in-state', action='store_true',
                   help='leave the replay buffer out of train_state.pt (smaller, inexact resume)')
    t.add_argument('--threads', type=int, default=0)
    t.add_argument('--no-progress', action='store_true')
    t.add_argument('--resume', action='store_true', help='continue the run in --out')
    t.add_argument('--out', required=True)
    t.set_defaults(func=cmd_train)

    o = sub.add_parser('train-offline', help='TD3 / TD3+BC from recorded bags')
    o.add_argument('--bags', nargs='+', required=True, help='bag dirs or .mcap files')
    o.add_argument('--observation', choices=KINDS, default='velocity_history')
    o.add_argument('--memory', type=int, default=10)
    o.add_argument('--with-params', action='store_true')
    o.add_argument('--algo', choices=['td3', 'td3bc'], default='td3bc')
    o.add_argument('--updates', type=int, default=50000)
    o.add_argument('--hidden', type=int, default=TD3_DEFAULTS['hidden'])
    o.add_argument('--batch-size', type=int, default=TD3_DEFAULTS['batch_size'])
    o.add_argument('--seed', type=int, default=0)
    o.add_argument('--namespace', default='', help='robot namespace inside the bags')
    o.add_argument('--preset', choices=sorted(PRESETS), default='paper')
    o.add_argument('--out', required=True, help='checkpoint to write')
    o.set_defaults(func=cmd_train_offline)

    lp = sub.add_parser('loop', help='collect (ROS) -> train on recordings -> redeploy')
    lp.add_argument('--iterations', type=int, default=3)
    lp.add_argument('--episodes-per-iteration', type=int, default=10)
    lp.add_argument('--observation', choices=KINDS, default='velocity_history')
    lp.add_argument('--memory', type=int, default=10)
    lp.add_argument('--with-params', action='store_true')
    lp.add_argument('--updates', type=int, default=20000, help='offline updates per iteration')
    lp.add_argument('--noise-std', type=float, default=0.04, help='exploration noise, m/s')
    lp.add_argument('--eval-episodes', type=int, default=200)
    lp.add_argument('--hidden', type=int, default=TD3_DEFAULTS['hidden'])
    lp.add_argument('--batch-size', type=int, default=TD3_DEFAULTS['batch_size'])
    lp.add_argument('--seed', type=int, default=0)
    lp.add_argument('--preset', choices=sorted(PRESETS), default='paper')
    lp.add_argument('--out', required=True)
    lp.set_defaults(func=cmd_loop)

    b = sub.add_parser('bench', help='benchmarks (ratios against a baseline in the same run)')
    b.add_argument('what', choices=['env', 'td3', 'ros', 'bag'])
    b.add_argument('--ckpt', default='checkpoints/velhist.pt', help='policy (bench ros)')
    b.add_argument('--controller', help='controller instead of --ckpt (bench ros)')
    b.add_argument('--episodes', type=int, default=3, help='episodes (bench ros)')
    b.add_argument('--viz', action='store_true',
                   help='bench ros: lockstep rate with and without a live viz_node')
    b.add_argument('--rounds', type=int, help='interleaved rounds (bench td3: 5, bench ros: 2, '
                   'with --viz: 8; bench bag: 3)')
    b.add_argument('--n', type=int, nargs='+', help='env counts (bench env)')
    b.add_argument('--rates', type=int, nargs='+',
                   help='bench bag: only the realtime streams at these steps/s (default: the '
                   'whole benchmark, then 1000 and 2000)')
    b.add_argument('--seconds', type=float, default=1.0, help='length of each timed window')
    b.set_defaults(func=cmd_bench)

    d = sub.add_parser('demo', help='the main job: ROS 2 closed loop of sim_node and '
                       'policy_node over DDS')
    d.add_argument('--ckpt', default=DEMO_CKPT)
    d.add_argument('--controller', help='run a classical controller instead of --ckpt')
    d.add_argument('--episodes', type=int, default=3)
    d.add_argument('--seed', type=int, default=0)
    d.add_argument('--preset', choices=sorted(PRESETS), default='paper')
    d.add_argument('--workdir', help='folder for the episode summary and node logs')
    d.add_argument('--rerun', default='runs/demo.rrd', help='rerun recording to write')
    d.set_defaults(func=cmd_demo)
    return p


def _td3_defaults() -> dict:
    from gyre_trainer.td3 import TD3Config
    return {f.name: f.default for f in dataclasses.fields(TD3Config)}


TD3_DEFAULTS = _td3_defaults()


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault('RERUN_TELEMETRY_ENABLED', 'false')  # as gyre_sim.viz.disable_analytics
    os.environ.setdefault('TELEMETRY_ENABLED', 'false')
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:  # Ctrl-C: what was written stays (train, experiment resume)
        print(f'gyre {args.cmd}: interrupted', file=sys.stderr)
        return 130
    except ClosedLoopError as e:  # a node of demo, loop or a ROS benchmark failed
        print(f'gyre {args.cmd}: {e}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
