"""`isg-hil optimal`: the fuel lower bound of a cycle by dynamic programming, beside our HCU."""

from __future__ import annotations

from pathlib import Path

from isg_hil.cli import options
from isg_hil.errors import UserError


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("optimal", help="the fuel lower bound of a cycle by dynamic programming, beside the "
                                              "rule-based HCU")
    options.add_segment(p)
    p.add_argument("--variant", default="torquesplit", help="only torquesplit (the hybrid)")
    p.add_argument("--soc", type=float, default=None, help="initial SoC (default bms.toml soc_initial)")
    p.add_argument("--terminal-soc", type=float, default=None, help="least SoC at the end (default: the initial SoC)")
    p.add_argument("--step", type=options.positive_float, default=1.0, metavar="S", help="DP time step (default 1 s)")
    p.add_argument("--soc-step", type=options.positive_float, default=0.0005,
                   help="SoC grid step (default 0.0005 = 0.05 %%)")
    p.add_argument("--controls", type=options.repeat, default=40,
                   help="ISG torque steps between its limits (default 40)")
    options.add_ecus(p)
    p.add_argument("--out", type=Path, required=True, help="directory for optimal.csv, summary.json, optimal.png")
    p.set_defaults(func=optimal)


def optimal(args) -> int:
    """The DP fuel bound of a cycle, its trajectories and the rule-based HCU's beside it."""
    from isg_hil.studies.optimal import fuel_bound, replay, rule_based_beside, write_bound, write_replay

    if args.variant != "torquesplit":
        raise UserError(f"--variant {args.variant}: the bound is for the torque-split hybrid (torquesplit)")
    bound = fuel_bound(args.cycle, args.step, args.soc_step, args.controls, args.soc, args.terminal_soc,
                       args.t_from, args.t_to, args.ecus)
    rule_dir = args.out / "rule_based"
    rule = rule_based_beside(bound, rule_dir)
    paths = write_bound(bound, args.out, rule_dir)
    print(f"least fuel {bound.fuel_total_g:.1f} g ({bound.l_per_100km:.3f} L/100 km), SoC {bound.soc_initial:.3f} -> "
          f"{bound.soc[-1]:.3f}, DP in {bound.wall_s:.1f} s ({len(bound.t)} steps of {bound.step_s:g} s x "
          f"{bound.soc_points} SoC points of {bound.soc_step:g} x {bound.controls + 1} ISG torques)")
    print(f"rule-based HCU on the same cycle: {rule['fuel']['grams']:.1f} g ({rule['fuel']['l_per_100km']:.3f} "
          f"L/100 km), SoC {rule['soc']['start']:.3f} -> {rule['soc']['end']:.3f} (not SoC-balanced: see "
          "docs/results.md, Table 3 extended)")
    again = replay(bound)
    print(f"the optimum replayed in the closed loop (oracle HCU, REG1 blending): {again.fuel_g:.1f} g, SoC -> "
          f"{again.soc_end:.3f}; the DP to that SoC: {again.bound_at_soc_end_g:.1f} g; replay {again.gap_pct:+.2f} %")
    for path in paths + [write_replay(again, args.out)]:
        print(path)
    return 0
