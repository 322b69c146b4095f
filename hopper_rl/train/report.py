"""The one-screen summary printed at the end of a run: greedy path against the oracle."""

from __future__ import annotations

from pathlib import Path


def _fmt(v: object) -> str:
    return "—" if v is None else str(v)


def format_summary(s: dict, run_dir: Path) -> str:
    g, o, fs = s["greedy"], s["oracle"], s["first_success"]
    verdict = "OPTIMAL (min energy)" if s["optimal"] else ("reaches goal, not optimal" if g["reached"]
                                                           else "does NOT reach the goal")
    lines = [
        f"hopper_rl  {s['agent']} / {s['replay']} replay on {s['terrain']}  (seed {s['seed']})",
        f"  frames {s['frames']}  episodes {s['episodes']}  updates {s['updates']}  "
        f"wall {s['wall_seconds']:.1f} s  ({s['frames_per_second']:.0f} frames/s)",
        "  first success: " + ("never" if fs is None else
                               f"episode {fs['episode']}, frame {fs['frames']}, {fs['seconds']:.1f} s"),
        f"  converged episode: {_fmt(s['converged_episode'])}",
        f"  greedy path : {verdict}",
        f"      energy {_fmt(g['energy'])}  steps {g['steps']}  discounted return {g['discounted_return']:.4f}",
        f"  oracle      : energy {o['min_energy']}  steps {o['min_energy_steps']}  "
        f"discounted optimum {o['discounted_optimum']:.4f}"
        + ("" if o["discounted_reaches_goal"] else " (the discounted optimum never goes)"),
        f"  outputs in {run_dir}",
    ]
    return "\n".join(lines)
