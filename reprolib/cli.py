"""reprolib: regenerate and check the paper's figures, tables and claims from the command line.

Each subcommand is a thin wrapper over a library function; the work lives in the modules.
Exit codes: 0 success, 1 a run failed (e.g. a notebook raised), 2 bad arguments or configuration,
130 interrupted (Ctrl-C; the message says how to resume).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from .profiles import PROFILE_NAMES
from .scenario import Scenario
from .validation import ConfigError

EXIT_INTERRUPTED = 130  # 128 + SIGINT, what shells report for Ctrl-C


class UsageError(Exception):
    """Bad command-line input: printed as ``reprolib: error: ...`` with exit code 2."""


def _writable_dir(value: str, flag: str) -> Path:
    """``value`` as an output folder that exists or can be created and written, else :class:`UsageError`.

    Checked before any work starts, and without creating anything: the nearest existing ancestor
    must be a folder in which a file can be created.
    """
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} = {value!r} is invalid: it is a file; must be a folder (existing or new)")
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise UsageError(f"{flag} = {value!r} is invalid: {str(probe)!r} is a file, so no folder can be made "
                         "under it; must be a folder (existing or new)")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as e:
        raise UsageError(f"{flag} = {value!r} is invalid: {str(probe)!r} is not writable ({e.strerror}); "
                         "must be a folder you can write") from None
    return path


def _load_scenario(args) -> Scenario:
    """``--scenario paper|coupled|FILE.toml`` (default paper), then ``--config`` overrides on top of it."""
    scn = Scenario.load(getattr(args, "scenario", None))
    return Scenario.from_toml(args.config, base=scn) if getattr(args, "config", None) else scn


def _print(result, as_json: bool, formatter) -> None:
    print(json.dumps(result, indent=2, sort_keys=True, default=str) if as_json else formatter(result))


# ---------------------------------------------------------------------------- subcommands
def cmd_scenario_show(args) -> int:
    print(_load_scenario(args).to_toml(), end="")
    return 0


def cmd_scenario_sensitivity(args) -> int:
    from . import sensitivity

    _print(sensitivity.run(_load_scenario(args), seed=args.seed, name=args.scenario), args.json, sensitivity.format)
    return 0


def cmd_reproduce(args) -> int:
    from . import reproduce
    from .provenance import repo_root

    build = repo_root() / "build"
    figures = _writable_dir(args.figures, "--figures").resolve() if args.figures else None
    try:
        records = reproduce.run(profile=args.profile, only=args.only, progress=not args.no_progress,
                                timeout=args.timeout, html=args.html, keep_going=args.keep_going,
                                build_dir=build, figures_dir=figures)
    except ValueError as e:
        raise UsageError(str(e)) from None
    except reproduce.Interrupted as e:
        print(f"reprolib reproduce: {e}", file=sys.stderr)
        return EXIT_INTERRUPTED
    for r in records:
        print(f"{r.get('status', '?'):>8}  {r.get('notebook', '?'):<32} {r.get('seconds', float('nan')):7.1f} s")
    print(reproduce.format_summary(json.loads((build / "reproduce.json").read_text(encoding="utf-8"))))
    failed = [r for r in records if r.get("status") != "ok"]
    return 1 if failed else 0


def cmd_bench(args) -> int:
    if args.target == "system":
        from . import bench as mod
    elif args.target == "env":
        from .env import bench as mod
    elif args.target == "competitors":
        from .competitors import bench as mod
    elif args.target == "runs":
        from .experiments import bench as mod
    else:
        from .learners import bench as mod
    if args.baseline is not None and args.target != "train":
        raise UsageError(f"--baseline is invalid for bench {args.target}: only bench train compares checkouts")
    if args.baseline_only and args.baseline is None:
        raise UsageError("--baseline-only is invalid without --baseline CHECKOUT")
    kw = {"baseline": args.baseline} if args.baseline is not None else {}
    if args.baseline_only:
        kw["baseline_only"] = True
    _print(mod.run(quick=args.quick, **kw), args.json, mod.format)
    return 0


def cmd_theory_check(args) -> int:
    from .theory import check

    if args.instances < 1:
        raise UsageError(f"--instances = {args.instances} is invalid: must be >= 1")
    extra = {}
    if args.adversarial_steps is not None:
        if args.adversarial_steps < 0:
            raise UsageError(f"--adversarial-steps = {args.adversarial_steps} is invalid: must be >= 0")
        extra["adversarial_steps"] = args.adversarial_steps
    out = _writable_dir(args.out, "--out") if args.out else None
    result = check.run_checks(instances=args.instances, seed=args.seed, out=out,
                              progress=not args.no_progress, **extra)
    _print(result, args.json, check.format_report)
    return 0


def cmd_train(args) -> int:
    from . import methods

    trainable = [m.id for m in methods.METHODS.values() if m.implemented and m.setting != "reference"]
    if args.method not in trainable:
        raise UsageError(f"METHOD = {args.method!r} is invalid: must be one of {', '.join(trainable)} "
                         f"(see `reprolib list methods`)")
    if args.episodes is not None and args.episodes < 1:
        raise UsageError(f"--episodes = {args.episodes} is invalid: must be >= 1")
    from .scenario import PRESETS

    # a preset travels by name (the run records it); a file is resolved here, so its errors exit 2
    scenario = args.scenario if args.scenario in PRESETS else Scenario.load(args.scenario)
    if args.out:
        from .provenance import remove_stale_temporaries

        out = _writable_dir(args.out, "--out")
        remove_stale_temporaries(out)  # left by a run killed while writing a checkpoint
    else:
        print("reprolib train: no --out given, so nothing is kept (no records, no checkpoint to resume "
              "from); pass --out DIR to keep the run", file=sys.stderr)
    try:
        record = methods.run(args.method, profile=args.profile, seed=args.seed, episodes=args.episodes,
                             out=args.out, scenario=scenario, progress=not args.no_progress)
    except KeyboardInterrupt:
        where = (f"{args.out} keeps the last checkpoint; run the same command again to resume" if args.out
                 else "nothing was kept (no --out)")
        print(f"reprolib train: interrupted; {where}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if hasattr(record, "summary"):  # learners: last return and where it lies between the reference policies
        summary = record.summary()
    else:
        last = record.episodes.tail(1).to_dict("records")
        summary = {"last_episode": last[0] if last else None}
    print(json.dumps({"method": args.method, "out": str(record.out) if record.out else None, **summary},
                     indent=2, default=str))
    return 0


def cmd_evaluate(args) -> int:
    from .learners.policy import evaluate

    if args.episodes < 1:
        raise UsageError(f"--episodes = {args.episodes} is invalid: must be >= 1")
    df = evaluate(args.run_dir, episodes=args.episodes, seed=args.seed, deterministic=not args.sampled, out=args.out)
    cols = [c for c in ("return", "random_return", "straight_line_return", "ee_bits_per_j") if c in df]
    print(json.dumps({"run_dir": args.run_dir, "episodes": len(df),
                      "out": args.out or str(Path(args.run_dir) / "evaluation.csv"),
                      "mean": {c: float(df[c].mean()) for c in cols}, "std": {c: float(df[c].std(ddof=0)) for c in cols}},
                     indent=2))
    return 0


def cmd_list_methods(args) -> int:
    from . import methods

    print(methods.describe())
    return 0


# ---------------------------------------------------------------------------- parser
class _HelpFormatter(argparse.HelpFormatter):
    """Plain help texts with each option's default appended (when it has a meaningful one)."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("%(default)" in text or default is None or default is False or default is argparse.SUPPRESS
                or not action.option_strings or action.nargs == 0 or "default:" in text):
            return text
        return f"{text} (default: %(default)s)" if text else "(default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    # Sub-parsers are created with the parent's class, so every subcommand gets the formatter.
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)


def _version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("reprolib")
    except importlib.metadata.PackageNotFoundError:  # a source tree that was never installed
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="reprolib", description=__doc__.split("\n\n")[0].split(": ", 1)[1],
                epilog=__doc__.split("\n\n")[1].split("\n", 1)[1])
    p.add_argument("--version", action="version", version=f"reprolib {_version()}")
    sub = p.add_subparsers(dest="command", required=True)

    sc = sub.add_parser("scenario", help="inspect scenarios").add_subparsers(dest="action", required=True)
    show = sc.add_parser("show", help="print the resolved scenario as TOML")
    sens = sc.add_parser("sensitivity", help="how much each decision of (P) moves EE (reference plan, random rollout)")
    for cmd in (show, sens):
        cmd.add_argument("--scenario", default="paper", help="preset (paper, coupled) or FILE.toml of overrides on paper")
        cmd.add_argument("--config", help="TOML file of overrides on top of --scenario")
    show.set_defaults(func=cmd_scenario_show)
    sens.add_argument("--seed", type=int, default=0, help="fading, random phases and rollout seed")
    sens.add_argument("--json", action="store_true", help="print one JSON object")
    sens.set_defaults(func=cmd_scenario_sensitivity)

    rp = sub.add_parser("reproduce", help="run the notebooks headlessly and regenerate the figures and tables",
                        description="Run the numbered notebooks headlessly. Without options (--profile paper) "
                                    "it regenerates the committed figures/ and paper/REPORT.md, both scenario "
                                    "presets, from the committed results in paper/results/ (no training); the "
                                    "other profiles write build/figures-PROFILE/ (figures/ stays untouched unless "
                                    "--figures figures is given) and smoke reads the committed smoke runs.")
    rp.add_argument("--profile", default="paper", choices=PROFILE_NAMES,
                    help="size of the run: paper = Section V from the committed results (default), quick = "
                         "minutes, smoke = seconds per notebook (CI)")
    rp.add_argument("--only", help="run only notebooks whose name matches these globs or substrings "
                                   "(comma-separated)")
    rp.add_argument("--figures", metavar="DIR",
                    help="write figures and tables here (default: figures/ for --profile paper, "
                         "build/figures-PROFILE/ otherwise)")
    rp.add_argument("--timeout", type=float, metavar="SECONDS",
                    help="seconds allowed per cell, rounded up to whole seconds (default: the profile's)")
    rp.add_argument("--html", action="store_true", help="also render executed notebooks to build/html/")
    rp.add_argument("--keep-going", action="store_true", help="run the remaining notebooks after a failure")
    rp.add_argument("--no-progress", action="store_true", help="no progress bar")
    rp.set_defaults(func=cmd_reproduce)

    bn = sub.add_parser("bench", help="speed benchmarks (ratios measured side by side in one run)")
    bn.add_argument("target", choices=["system", "env", "train", "competitors", "runs"])
    bn.add_argument("--json", action="store_true", help="print one JSON object")
    bn.add_argument("--quick", action="store_true", help="fewer repetitions")
    bn.add_argument("--baseline", metavar="CHECKOUT",
                    help="train: also measure the reprolib checkout at CHECKOUT (e.g. main before a change) side by "
                         "side with this one, alternating in fresh processes")
    bn.add_argument("--baseline-only", action="store_true",
                    help="train: measure only the side-by-side comparison with --baseline (paper-profile ours-mb, "
                         "quick-profile ours-mb and dppo)")
    bn.set_defaults(func=cmd_bench)

    th = sub.add_parser("theory", help="appendix theory checks").add_subparsers(dest="action", required=True)
    ck = th.add_parser("check", help="check every appendix result on tabular networked MDPs")
    ck.add_argument("--instances", type=int, default=200, help="random instances per result")
    ck.add_argument("--seed", type=int, default=0, help="master seed (the check is deterministic under it)")
    ck.add_argument("--adversarial-steps", type=int, default=None,
                    help="search evaluations per result (default: the package's)")
    ck.add_argument("--json", action="store_true", help="print one JSON object")
    ck.add_argument("--out", metavar="DIR", help="folder for the worst instances and theory_check.json")
    ck.add_argument("--no-progress", action="store_true", help="no progress bar")
    ck.set_defaults(func=cmd_theory_check)

    tr = sub.add_parser("train", help="train one method and write tidy records")
    tr.add_argument("method", help="method id (see: reprolib list methods)")
    tr.add_argument("--profile", default="smoke", choices=PROFILE_NAMES, help="size of the run")
    tr.add_argument("--seed", type=int, default=0, help="the one seed of the run")
    tr.add_argument("--scenario", default="paper", help="preset (paper, coupled) or FILE.toml of overrides on paper")
    tr.add_argument("--episodes", type=int, help="training episodes (default: the profile's)")
    tr.add_argument("--out", metavar="DIR",
                    help="run folder for records and checkpoints; running the same command again resumes "
                         "(default: none, nothing is kept)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("evaluate", help="evaluate a trained run's policy on held-out environment seeds")
    ev.add_argument("run_dir")
    ev.add_argument("--episodes", type=int, default=10)
    ev.add_argument("--seed", type=int, default=0, help="seed of the held-out episode seeds")
    ev.add_argument("--sampled", action="store_true", help="sample actions instead of the deterministic mode")
    ev.add_argument("--out", help="CSV path (default RUN_DIR/evaluation.csv)")
    ev.set_defaults(func=cmd_evaluate)

    ls = sub.add_parser("list", help="list registries").add_subparsers(dest="action", required=True)
    lm = ls.add_parser("methods", help="the learning methods with a one-line description each")
    lm.set_defaults(func=cmd_list_methods)

    from .experiments.command import add_parser as add_runs  # reprolib runs plan|run|status
    add_runs(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = None
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except (UsageError, ConfigError) as e:
        print(f"reprolib: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # subcommands that can resume say how themselves
        print(f"reprolib{' ' + args.command if args else ''}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
