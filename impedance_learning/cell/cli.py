"""``impedance_cell``: the command line of the cell. Argument parsing only; the work is in plain functions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from impedance_learning.core.errors import ConfigError, ImpedanceError, ModelError


def _add_run(sub) -> None:
    """``run``: a scenario in-process or on the node graph."""
    from impedance_learning.ros.interfaces import DEFAULT_RECORD_PROFILE, NO_BAG, RECORD_PROFILES

    from .orchestrator import REALTIME_LOOP_PRIORITY, STALL_TIMEOUT_S  # (orchestrator.py loads rclpy only to run)

    run = sub.add_parser("run", help="run a scenario and write run.json")
    run.add_argument("--in-process", action="store_true",
                     help="run simulator, controller and learners in this one process")
    run.add_argument("--scenario", required=True, help="scenario name (config/scenarios/NAME.yaml) or YAML path")
    run.add_argument("--out", default=None, help="output directory: the bag, run.json and logs (default: bags/<scenario>-<UTC time>)")
    run.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    run.add_argument("--quiet", action="store_true", help="do not print the per-trial table")
    run.add_argument("--nodes", default=None, help="graph: start only these nodes (comma-separated: "
                     "sim,controller,learner,env_id), the others run elsewhere on the same domain")
    run.add_argument("--batch", type=int, default=None,
                     help="learner (PCN, VCN, FCN): steps per batch of samples, N (default: in-process the "
                          "scenario's, 1 as in the paper; on the graph 10)")
    run.add_argument("--delay", type=int, default=None,
                     help="learner: steps from a batch's last sample to the use of its weights, D (graph: 20)")
    run.add_argument("--env-batch", type=int, default=None, help="env_id (EINs, grasp): steps per batch, N_e "
                     "(graph: 1; real time: 10)")
    run.add_argument("--env-delay", type=int, default=None, help="env_id: delay of its weights, D_e (graph: 2; "
                     "real time: 20)")
    run.add_argument("--realtime", action="store_true",
                     help="graph: the simulator steps at wall-clock pace (default: lockstep)")
    run.add_argument("--loop-priority", type=int, default=None, metavar="N",
                     help="graph: SCHED_FIFO priority of the controller's step loop and its Fast DDS threads, "
                          "the simulator's one above it (parameter loop_priority; 0: the default policy for both; "
                          f"0-98; default: {REALTIME_LOOP_PRIORITY} in real time, the parameter files' value in lockstep)")
    run.add_argument("--stall-timeout", type=float, default=None, metavar="S",
                     help="graph: a node whose /diagnostics are not heard, or sim time that does not advance, for S "
                          f"seconds stops the cell naming it, exit code 1 (default {STALL_TIMEOUT_S:g})")
    run.add_argument("--record", default=DEFAULT_RECORD_PROFILE, choices=tuple(RECORD_PROFILES), metavar="PROFILE",
                     help="the bag's recording profile: " + "; ".join(f"{p} ({what})" for p, what in RECORD_PROFILES.items())
                          + f" (default {DEFAULT_RECORD_PROFILE}; docs/interfaces.md)")
    run.add_argument("--no-record", dest="record", action="store_const", const=NO_BAG,
                     help=f"the same as --record {NO_BAG}")
    run.add_argument("--affinity", default="auto", choices=("auto", "none"),
                     help="graph: auto (default) runs sim and controller on one CPU and the learners on the "
                          "others in lockstep, and leaves placement to the OS in real time (measured: "
                          "docs/performance.md); none leaves it to the OS")
    run.add_argument("--params-dir", default=None,
                     help="graph: the nodes' parameter files (<executable>.yaml) from this directory "
                          "(default: the package's config/)")
    run.add_argument("--secure", default=None, metavar="DIR",
                     help="graph: every participant on TLS over TCP with the certificates of DIR (keys init), "
                          "mutual authentication, no shared memory or UDP, discovery through a server this run starts")
    run.add_argument("--discovery", default=None, metavar="ADDRESS:PORT",
                     help="with --secure: where the discovery server listens and the nodes find it (default "
                          "127.0.0.1 and 47300 + ROS_DOMAIN_ID); nodes on other hosts get it in "
                          "IMPEDANCE_CELL_DISCOVERY")


def _add_study_options(parser) -> None:
    """What sweep and ablate share: the recording of each run and where the runs run."""
    from impedance_learning.ros.interfaces import DEFAULT_RECORD_PROFILE, RECORD_PROFILES

    parser.add_argument("--record", default=DEFAULT_RECORD_PROFILE, choices=tuple(RECORD_PROFILES),
                        help="each run's bag: lean (default: what report, play and the Foxglove view need), all "
                             "(every topic), none")
    parser.add_argument("--scheduler", default=None, metavar="tls://HOST:PORT",
                        help="run each run as a task of the Dask cluster there (impedance_cell scheduler, "
                             "impedance_cell worker), with --keys")
    parser.add_argument("--keys", default=None, metavar="DIR",
                        help="with --scheduler: the cell's key directory (keys init): TLS as study-client")


def _add_cluster(sub) -> None:
    """``scheduler``, ``worker``, ``fetch``: a study's Dask cluster (cell/cluster.py)."""
    sch = sub.add_parser("scheduler", help="Dask's scheduler (dask scheduler) on TLS with the cell's keys")
    sch.add_argument("--keys", required=True, metavar="DIR", help="the cell's key directory (study-scheduler)")
    sch.add_argument("--host", default="", help="the address to listen on (default: Dask's)")
    sch.add_argument("--port", type=int, default=8786, help="the port (default 8786)")
    wrk = sub.add_parser("worker", help="a Dask worker (dask worker) on TLS with the cell's keys, SLOTS runs at "
                         "a time")
    wrk.add_argument("scheduler", metavar="tls://HOST:PORT", help="the scheduler's address")
    wrk.add_argument("--keys", required=True, metavar="DIR", help="the cell's key directory (study-worker)")
    wrk.add_argument("--slots", type=int, default=1, help="runs at a time (default 1; a graph run takes 2 CPUs)")
    wrk.add_argument("--runs", default=None, metavar="DIR",
                     help="where this worker's runs, bags and logs go (default bags/studies)")
    wrk.add_argument("--name", default=None, help="the worker's name (default: Dask's)")
    fet = sub.add_parser("fetch", help="bring a study run's bag and logs from the worker's host that has them")
    fet.add_argument("run_dir", help="a run directory of a study (with location.json)")
    fet.add_argument("--scheduler", required=True, metavar="tls://HOST:PORT", help="the study's scheduler")
    fet.add_argument("--keys", required=True, metavar="DIR", help="the cell's key directory (study-client)")


def _add_studies(sub) -> None:
    """``sweep``, ``ablate``, ``results``: many runs and their tables."""
    swp = sub.add_parser("sweep", help="run a scenario for many seeds in parallel; a table of median, min, max")
    swp.add_argument("--scenario", required=True, help="scenario name or YAML path")
    swp.add_argument("--seeds", default="1-10", help="seeds: 1-10, 1,3,5 or 4 (default 1-10)")
    swp.add_argument("--graph", action="store_true", help="on the node graph (each run in a domain of its own)")
    swp.add_argument("--processes", type=int, default=None, help="runs at a time (default: the CPUs)")
    swp.add_argument("--out", default=None, help="output directory (default: bags/sweep-<scenario>-<UTC time>)")
    _add_study_options(swp)
    abl = sub.add_parser("ablate", help="the scenario with each learned part switched off in turn, over seeds")
    abl.add_argument("--scenario", required=True, help="scenario name or YAML path (contact or crank task)")
    abl.add_argument("--seeds", default="1-3", help="seeds (default 1-3)")
    abl.add_argument("--variants", default="ablations", choices=("ablations", "deviations", "unprinted"),
                     help="ablations (default): each learned part switched off; deviations: each deviation from "
                          "the paper undone, each option switched on; unprinted: each number the paper does not "
                          "print at a third and three times its value (docs/method.md)")
    abl.add_argument("--processes", type=int, default=None, help="runs at a time (default: the CPUs)")
    abl.add_argument("--out", default=None, help="output directory (default: bags/ablate-<scenario>-<UTC time>)")
    _add_study_options(abl)
    abl.add_argument("--update", nargs="*", default=[], metavar="FILE",
                     help="write the tables between <!-- BEGIN <variants>-<scenario> --> and its END of each FILE")
    cmp_ = sub.add_parser("compare", help="two runs of one scenario side by side, trial by trial (a real-time "
                          "run against the lockstep one on the same schedule)")
    cmp_.add_argument("base", help="run directory (run.json) compared against")
    cmp_.add_argument("other", help="run directory (run.json) compared")
    res = sub.add_parser("results", help="the results table (the paper's claims, measured, with targets) from "
                         "run directories")
    res.add_argument("runs", nargs="+", help="run directories (each with run.json)")
    res.add_argument("--sweep", nargs="*", default=[], help="sweep directories, one per run directory, in order")
    res.add_argument("--update", nargs="*", default=[], metavar="FILE",
                     help="write the table between <!-- BEGIN results --> and <!-- END results --> of each FILE "
                          "(and each run's per-trial regions table between <!-- BEGIN regions-<scenario> --> and "
                          "its END, where FILE has that part)")
    res.add_argument("--ablation", nargs="*", default=[], metavar="DIR",
                     help="also write the tables of these `ablate` output directories into the FILEs that have "
                          "a <!-- BEGIN <variants>-<scenario> --> part (one at least)")


def _add_bag_tools(sub) -> None:
    """``play``, ``render``, ``report``, ``recover``: what a bag gives; ``view``."""
    from .view import DEFAULT_PORT, DEFAULT_RATE_HZ, NO_CELL_S  # (view.py loads foxglove and rclpy only to serve)

    play = sub.add_parser("play", help="republish a bag as ros2 bag play does")
    play.add_argument("bag", help="bag directory (with metadata.yaml) or .mcap file")
    play.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    play.add_argument("--loop", action="store_true", help="start again at the end")
    play.add_argument("--topics", nargs="+", default=None, help="play only these topics")
    play.add_argument("--start", type=float, default=0.0, help="start this many seconds into the bag")
    play.add_argument("--clock", type=float, nargs="?", const=40.0, default=None, metavar="HZ",
                      help="publish the playback time on /clock at HZ (default 40) instead of the recorded /clock")
    play.add_argument("--delay", type=float, default=0.0, help="wait this long [s] after creating the publishers")
    play.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                      help="then wait up to S seconds until every topic has a subscriber")
    view = sub.add_parser("view", help="serve the running cell (or a bag) on Foxglove's WebSocket protocol")
    view.add_argument("--domain", type=int, default=None, help="the cell's ROS_DOMAIN_ID (default: the environment's)")
    view.add_argument("--bag", default=None, help="serve this recorded run instead, with play, pause and seek")
    view.add_argument("--port", type=int, default=DEFAULT_PORT,
                      help=f"WebSocket port (default {DEFAULT_PORT}, as Foxglove expects)")
    view.add_argument("--host", default="127.0.0.1", help="address to listen on (default localhost; another "
                      "needs --tls-cert and --tls-key)")
    view.add_argument("--tls-cert", default=None, help="PEM certificate for the WebSocket (wss://)")
    view.add_argument("--tls-key", default=None, help="its PEM key")
    view.add_argument("--secure", default=None, metavar="DIR", help="join a secure cell as the identity 'view' of "
                      "this key directory (keys init makes it; keys add view for an older one)")
    view.add_argument("--seconds", type=float, default=None, help="stop after this long (default: Ctrl-C)")
    view.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ, metavar="HZ", help="live: messages a second "
                      f"served of each per-step topic, the newest at each poll (default {DEFAULT_RATE_HZ:g}; 0: every "
                      "message)")
    view.add_argument("--wait", type=float, default=NO_CELL_S, help="live: exit 2 if no cell is heard in the domain "
                      f"within this long [s] (default {NO_CELL_S:g})")
    render = sub.add_parser("render", help="draw a bag's /cell/markers to a PNG (Foxglove's 3D view, from above)")
    render.add_argument("bag", help="bag directory or .mcap file recorded on the node graph")
    render.add_argument("out", help="PNG file to write")
    render.add_argument("--times", type=float, nargs="+", default=None,
                        help="sim times [s] to draw (default: the middle of each phase)")
    rep = sub.add_parser("report", help="the paper's figures, metrics.json and report.md from a bag alone")
    rep.add_argument("bag", help="bag directory or .mcap file")
    rep.add_argument("--out", default=None, help="output directory (default: BAG/report)")
    rec = sub.add_parser("recover", help="finish an unfinished bag (recorder killed): no complete chunk is lost")
    rec.add_argument("bag", help="bag directory holding <name>_0.mcap without metadata.yaml")


def _add_machine_tools(sub) -> None:
    """``bench``, ``latency``, ``slowdown``: this machine and the cell's speed on it."""
    bench = sub.add_parser("bench", help="steps per second of the in-process contact-learning loop")
    bench.add_argument("--repeats", type=int, default=3, help="contact trials to time (default 3)")
    bench.add_argument("--graph", action="store_true",
                       help="also the rclpy ping-pong and the node graph's real-time factor and memory")
    bench.add_argument("--graph-runs", type=int, default=3, help="graph runs of the bench scenario (default 3)")
    lat = sub.add_parser("latency", help="how late this machine wakes a top-priority 1 kHz thread on each CPU "
                         "(cyclictest-like): the floor under real-time deadline misses")
    lat.add_argument("--seconds", type=float, default=30.0, help="how long to probe (default 30)")
    slow = sub.add_parser("slowdown", help="emulate a slow phase of this VM: take a fraction of every CPU in "
                          "short top-priority bursts, until the time is up or Ctrl-C")
    slow.add_argument("--fraction", type=float, required=True, help="share of each CPU to take, in (0, 1)")
    slow.add_argument("--burst-ms", type=float, default=0.1, help="mean burst length [ms] (default 0.1)")
    slow.add_argument("--seconds", type=float, default=3600.0, help="how long (default 3600)")


def _add_keys(sub) -> None:
    """``keys``: the secure mode's certificates."""
    keys = sub.add_parser("keys", help="the cell's certificate authority and its participants' certificates "
                          "and keys, for --secure (openssl)")
    ksub = keys.add_subparsers(dest="keys_command", required=True)
    kinit = ksub.add_parser("init", help="a new key directory: a CA, and a certificate and key for each node, "
                            "the orchestrator and an operator")
    kinit.add_argument("dir", help="the directory to make (refused if it exists)")
    kinit.add_argument("--days", type=int, default=365, help="validity of the certificates [days] (default 365)")
    kadd = ksub.add_parser("add", help="one more identity, signed by the directory's CA")
    kadd.add_argument("name", help="its name (the certificate's CN; files NAME.pem and NAME.key)")
    kadd.add_argument("--dir", required=True, help="the key directory (made by keys init)")
    kadd.add_argument("--days", type=int, default=365, help="validity [days] (default 365)")
    kenv = ksub.add_parser("env", help="write an identity's Fast DDS profile for stock tools (ros2 CLI, Foxglove "
                           "bridge) and print the shell variables that select it: "
                           "eval \"$(impedance_cell keys env ...)\"")
    kenv.add_argument("dir", help="the key directory")
    kenv.add_argument("--out", required=True, help="where to write the profile and the OpenSSL configuration")
    kenv.add_argument("--identity", default="operator", help="whose certificate (default operator)")
    kenv.add_argument("--discovery", default=None, metavar="ADDRESS:PORT",
                      help="the cell's discovery server (default 127.0.0.1 and 47300 + ROS_DOMAIN_ID)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="impedance_cell",
                                     description="On-line impedance learning cell (PCN, VCN, FCN, EIN).")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_run, _add_studies, _add_cluster, _add_bag_tools, _add_machine_tools, _add_keys):
        add(sub)
    return parser


def _bag_error(command: str, exc: ConfigError) -> None:
    """One line on stderr: 'impedance_cell <command>: <what is wrong>'."""
    from impedance_learning.bag.reader import BagReadError

    print(f"impedance_cell {exc}" if isinstance(exc, BagReadError) else f"impedance_cell {command}: {exc}",
          file=sys.stderr)


def _bag_command(args) -> int:
    """play, render, report, recover: a bag that cannot be used is one line on stderr and exit code 2."""
    try:
        if args.command == "play":
            from impedance_learning.bag.play import play

            try:
                n = play(args.bag, args.rate, args.loop, args.topics, args.start, args.clock, args.delay,
                         wait_for_subscribers=args.wait_for_subscribers)
            except KeyboardInterrupt:
                return 0
            message = f"played {n} messages"
        elif args.command == "render":
            from impedance_learning.bag.render import render

            message = f"wrote {render(args.bag, args.out, args.times)}"
        elif args.command == "report":
            from impedance_learning.bag.report import report

            message = f"wrote {report(args.bag, args.out) / 'report.md'}"
        else:
            from impedance_learning.bag.recover import recover

            r = recover(args.bag)
            message = (f"recovered {r['messages']} messages on {r['topics']} topics up to log time "
                       f"{r['last_log_time_s']:.3f} s into {args.bag} (the original is kept as {r['kept']})")
    except ConfigError as exc:
        _bag_error(args.command, exc)
        return 2
    print(message, file=sys.stderr)
    return 0


def _terminate(signum, frame):
    """SIGTERM ends the orchestrator as Ctrl-C does: its nodes are stopped (SIGINT, SIGTERM, SIGKILL)."""
    raise KeyboardInterrupt


def _run(args) -> int:
    from .run import run_command

    try:
        nodes = None if args.nodes is None else [n.strip() for n in args.nodes.split(",") if n.strip()]
        schedule = {k: v for k, v in (("batch", args.batch), ("delay", args.delay), ("env_batch", args.env_batch),
                                      ("env_delay", args.env_delay)) if v is not None}
        return run_command(args.scenario, args.out, args.seed, quiet=args.quiet, graph=not args.in_process,
                           nodes=nodes, schedule=schedule, affinity=args.affinity,
                           realtime=args.realtime, record=args.record, params_dir=args.params_dir,
                           loop_priority=args.loop_priority, secure=args.secure, discovery=args.discovery,
                           stall_timeout=args.stall_timeout)
    except (ConfigError, ModelError) as exc:
        print(f"impedance_cell run: bad scenario or configuration: {exc}", file=sys.stderr)
        return 2
    except ImpedanceError as exc:
        print(f"impedance_cell run: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # in-process (the graph's runner handles its own): the bag is finished
        print("impedance_cell run: interrupted", file=sys.stderr)
        return 130


def _results(args) -> int:
    from .results import results_markdown, update, update_regions
    from .sweep import ablation_tables

    try:
        text = results_markdown([Path(r) for r in args.runs], [Path(s) for s in args.sweep])
        for f in args.update:
            update(Path(f), text)
            update_regions(Path(f), [Path(r) for r in args.runs])
        for d in args.ablation:  # into each FILE that has its part; at least one must
            name, table = ablation_tables(Path(d))
            files = [Path(f) for f in args.update if f"<!-- BEGIN {name} -->" in Path(f).read_text()]
            if args.update and not files:
                raise ConfigError("--ablation", f"no FILE has a <!-- BEGIN {name} --> part")
            for f in files:
                update(f, table, name)
    except (ConfigError, OSError, ValueError) as exc:
        print(f"impedance_cell results: {exc}", file=sys.stderr)
        return 2
    print(text)
    return 0


def _study(args) -> int:
    """``sweep`` and ``ablate``: a bad option, an unreachable or refusing scheduler is one line and exit 2
    (nothing submitted); Ctrl-C stops every run (exit 130)."""
    from .run import default_out
    from .sweep import ablate, parse_seeds, sweep

    try:
        seeds = parse_seeds(args.seeds)
        out = Path(args.out) if args.out else default_out(f"{args.command}-{Path(args.scenario).stem}")
        where = {"record": args.record, "scheduler": args.scheduler, "keys": args.keys}
        if args.command == "sweep":
            md = sweep(args.scenario, seeds, out, graph=args.graph, processes=args.processes, **where)
        else:
            md = ablate(args.scenario, seeds, out, processes=args.processes, variants=args.variants, **where)
            if args.update:
                from .results import update
                from .sweep import ablation_tables

                name, table = ablation_tables(out)
                for f in args.update:
                    update(Path(f), table, name)
    except ConfigError as exc:
        print(f"impedance_cell {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"impedance_cell {args.command}: interrupted: every run stopped", file=sys.stderr)
        return 130
    print(md.read_text())
    print(f"wrote {md}", file=sys.stderr)
    return 0


def _cluster(args) -> int:
    """``scheduler``, ``worker`` (Dask's command in place of this process), ``fetch``."""
    from .cluster import fetch, scheduler_argv, serve, worker_argv

    try:
        if args.command == "fetch":
            names = fetch(Path(args.run_dir), args.scheduler, args.keys)
            print(f"impedance_cell fetch: wrote {', '.join(names) or 'nothing'} into {args.run_dir}", file=sys.stderr)
            return 0
        if args.command == "scheduler":
            return serve("scheduler", scheduler_argv(args.keys, args.host, args.port))
        return serve("worker", worker_argv(args.scheduler, args.keys, args.slots, args.name), args.runs)
    except ConfigError as exc:
        print(f"impedance_cell {args.command}: {exc}", file=sys.stderr)
        return 2


def _keys(args) -> int:
    from .keys import main as keys_main

    if args.keys_command == "init":
        return keys_main("init", args.dir, days=args.days)
    if args.keys_command == "env":
        return keys_main("env", args.dir, args.identity, out=args.out, discovery=args.discovery)
    return keys_main("add", args.dir, args.name, days=args.days)


def _machine(args) -> int:
    """``latency``, ``slowdown``, ``bench``."""
    if args.command == "latency":
        from impedance_learning.bench.latency import main as latency_main

        return latency_main(args.seconds)
    if args.command == "slowdown":
        from impedance_learning.bench.slowdown import main as slowdown_main

        return slowdown_main(args.fraction, args.burst_ms, args.seconds)
    from impedance_learning.bench.bench import main as bench_main

    return bench_main(args.repeats, graph=args.graph, graph_runs=args.graph_runs)


def _compare(args) -> int:
    from .compare import lines

    try:
        print("\n".join(lines(args.base, args.other)))
    except ConfigError as exc:
        print(f"impedance_cell compare: {exc}", file=sys.stderr)
        return 2
    return 0


def _view(args) -> int:
    """``view``: one line and exit 2 on bad input (cell/view.py)."""
    from .view import main as view_main

    try:
        return view_main(args)
    except ConfigError as exc:
        print(f"impedance_cell view: {str(exc).removeprefix('view: ')}", file=sys.stderr)
        return 2


_COMMANDS = {"view": _view, "run": _run, "results": _results, "compare": _compare, "sweep": _study, "ablate": _study, "keys": _keys,
             "scheduler": _cluster, "worker": _cluster, "fetch": _cluster,
             "latency": _machine, "slowdown": _machine, "bench": _machine}


def main(argv: list[str] | None = None) -> int:
    import signal

    # Ctrl-C semantics however it was started: a non-interactive shell starts a background job (``cmd &``)
    # with SIGINT ignored, and Python keeps an inherited SIG_IGN; SIGTERM does what SIGINT does
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _terminate)
    args = build_parser().parse_args(argv)
    if args.command in ("play", "render", "report", "recover"):
        return _bag_command(args)
    return _COMMANDS[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
