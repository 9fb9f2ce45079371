"""benchmarks/last_run.md from the JSON of the last `make bench` (benchmarks/last_run/): one
formatter per section, the targets of every section gathered at the end.

Usage: python benchmarks/render.py [RUN_DIR]  (default benchmarks/last_run; writes
RUN_DIR/../last_run.md and prints it)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

RUN_FILE = "run.json"  # the run: machine, date, load, speed probe, its sections in order


def _pair(mp) -> str:
    return f"{mp[0]:.3f} / {mp[1]:.3f}"


def header(run: dict) -> list[str]:
    """The title and the machine line."""
    return [
        "# smfbench benchmarks",
        "",
        f"{run['processor']}, {run['cores']} cores, Python {run['python']}, {run['date']}, "
        f"load average at start {run['load']:.2f}, machine-speed probe {run['probe_s']:.2f} s"
        + (f", arithmetic {run['arithmetic']}" if "arithmetic" in run else ""),
        "",
    ]


def steps(d: dict) -> list[str]:
    lines = [
        f"## Time per control step (mixed scene, trials 0-{d['episodes'] - 1}, 1 process)",
        "",
        "Ratio = (estimator + QP build + QP solve) / QP solve of each trial's per-step means, "
        "median over the trials (the Python around the QP solver against the solver itself).",
        "",
        "| controller | backend | steps | estimator median / p95 [ms] |"
        " QP build median / p95 [ms] | QP solve median / p95 [ms] |"
        " whole step median / p95 [ms] | solver iterations mean / median / p95 | ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in d["rows"]:
        total, it = r["step_ms"], r["iterations"]
        lines.append(
            f"| {r['controller']} | {r['backend']} | {r['steps']} | {_pair(r['estimator_ms'])} | "
            f"{_pair(r['build_ms'])} | {_pair(r['solve_ms'])} | **{total[0]:.3f}** / "
            f"{total[1]:.3f} | {it[0]:.1f} / {it[1]:.0f} / {it[2]:.0f} | {r['ratio']:.2f} |"
        )
    return [*lines, ""]


def safety(d: dict) -> list[str]:
    lines = []
    for t in d["tables"]:
        lines += [
            f"## Safety filter: time per control step (map_random scenes, bias x1, trials "
            f"0-{d['episodes'] - 1}, 1 process, QP by {t['qp']})",
            "",
            "Whole step = estimator + QP build + QP solve (+ the safety filter: its certificates "
            "of the MPC input and, when overriding, of the backup input). Ratio = filtered median "
            "/ unfiltered median (different trajectories: the filter changes where the vehicle "
            f"goes). {_step_method(d)}",
            "",
            "| controller | steps | whole step median / p95 [ms] | filter median / p95 [ms] |"
            " ratio to unfiltered |",
            "|---|---|---|---|---|",
        ]
        lines += [*_step_rows(t["rows"], with_filter=True), ""]
    return lines


def _step_method(d: dict) -> str:
    """How the paired step timer measured (sections/safety.step_times)."""
    if "repeats" not in d:  # a run stored before the timer repeated its episodes
        return ""
    turns = "run by run" if d.get("interleaved") else "trial by trial"
    return (
        f"The pair's controllers take turns {turns}, each episode run {d['repeats']} "
        "times; a step's time is its fastest run (the episode is the same computation each time)."
    )


def _step_rows(rows: list[dict], with_filter: bool) -> list[str]:
    """A paired step timer's rows (sections/safety.step_times): controller, steps, whole step
    median / p95, (the filter's,) ratio to the pair's first."""
    out = []
    for r in rows:
        total = r["step_ms"]
        filt = ""
        if with_filter:
            filt = f"{_pair(r['filter_ms'])} | " if r["filter_ms"] else "- | "
        out.append(
            f"| {r['controller']} | {r['steps']} | **{total[0]:.3f}** / {total[1]:.3f} | {filt}"
            + (f"{r['ratio']:.2f} |" if r["variant"] else "1 |")
        )
    return out


def tube(d: dict) -> list[str]:
    lines = [
        f"## Tube: time per control step (map_random scenes, bias x1, trials "
        f"0-{d['episodes'] - 1}, 1 process, QP by daqp)",
        "",
        "Whole step = estimator + QP build (the tube's propagation included) + QP solve (+ the "
        "safety filter). Ratio = tube median / the zonotopic SMF-MPC's median (different "
        f"trajectories). {_step_method(d)}",
        "",
    ]
    header = ["| controller | steps | whole step median / p95 [ms] | ratio |", "|---|---|---|---|"]
    lines += [*header, *_step_rows(d["rows"], with_filter=False), ""]
    if d.get("walls"):  # the same against the zonotopic SMF-MPC with the workspace constraint
        lines += [
            "The tube preset also constrains the workspace (the nearer wall of each axis: 2 N "
            "more soft rows in the QP). Against the zonotopic SMF-MPC with the same constraint, "
            "the tube's own "
            "propagation and input box (same method, another run of the tube):",
            "",
            *header,
            *_step_rows(d["walls"], with_filter=False),
            "",
        ]
    return lines


def _no_reference() -> list[str]:
    return ["(tests/reference_impl.py not found: nothing to compare)", ""]


def hotspots(d: dict) -> list[str]:
    lines = ["## Hot spots: new against the reference implementation (best of 5)", ""]
    if d["rows"] is None:
        return lines + _no_reference()
    lines += ["| function | reference [us] | new [us] | speed-up |", "|---|---|---|---|"]
    for r in d["rows"]:
        t_old, t_new = r["reference_us"], r["new_us"]
        lines.append(f"| {r['function']} | {t_old:.1f} | {t_new:.1f} | {t_old / t_new:.1f}x |")
    return [*lines, ""]


def episode(d: dict) -> list[str]:
    parts = d["parts"]
    lines = [
        f"## Episode profile (map_safety's random scenes, {d['noise']} noise, trials "
        f"0-{d['episodes'] - 1}, QP by {d['qp']}, 1 process)",
        "",
        "Share of each controller's episode time by part: the product's functions timed by "
        "perf_counter wrappers set from outside, each function's own time (the wrapped functions "
        "it calls subtracted). Scene draw and A* path: the trial's, split evenly among its "
        f"{d['controllers']} controllers (per trial {d['scene_ms_per_trial']:.0f} ms and "
        f"{d['astar_ms_per_trial']:.0f} ms). Episode set-up: the solver, estimator and safety "
        "filter objects. Estimator: predict + update. Reference: the path projection and "
        "horizon. Linearisation + condensing: the MPC step outside its QP backend's solve "
        "(rollout, linearisation, margins, risk, QP assembly) and DAQP's condensing. QP: the "
        "backend's solve without the condensing. Plant + noise: the plant step and the noise "
        "draw. Recording: the per-step log and the trial's record; containment check: the "
        "set's test of the true state (recorded). Rest: the loop's own Python. All-in: the "
        "episode's time with its share of the set-up, per control step; / QP: that over the "
        "QP's own time per step; wrapped / plain: the instrumented episode's time over the "
        "same episode unwrapped (the timers' overhead, inside the parts); CPU / wall: the "
        "instrumented episodes' thread CPU time over their wall time (below 1: the process "
        "waited for a core, and the shares carry that wait where it fell).",
        "",
        "| controller | steps | all-in [ms/step] | / QP | "
        + " | ".join(h for _, h in parts)
        + " | wrapped / plain | CPU / wall |",
        "|---|---|---|---|" + "---|" * len(parts) + "---|---|",
    ]
    for r in d["rows"]:
        shares = " | ".join(f"{100 * r['share'][k]:.1f}%" for k, _ in parts)
        lines.append(
            f"| {r['controller']} | {r['steps']} | **{r['all_in_ms_per_step']:.3f}** | "
            f"{r['all_in_over_qp']:.1f} | {shares} | {r['instrumented_over_plain']:.2f} | "
            f"{r.get('cpu_over_wall', float('nan')):.2f} |"
        )
    split = d.get("linearisation_parts")
    if split:
        lines += [
            "",
            "Linearisation + condensing, split (share of the same episode time):",
            "",
            "| controller | " + " | ".join(h for _, h in split) + " |",
            "|---|" + "---|" * len(split),
        ]
        for r in d["rows"]:
            shares = " | ".join(f"{100 * r['linearisation_share'][k]:.1f}%" for k, _ in split)
            lines.append(f"| {r['controller']} | {shares} |")
    floors = [r for r in d["rows"] if "floor_over_qp" in r]
    if floors:
        lines += [
            "",
            "The compiled floor: every compiled kernel the product calls from Python, timed in a "
            "third run of the same episodes (the A* path's shared as above), and the QP's own "
            "time: what a control step would cost with no Python at all, the compiled work as "
            "it is.",
            "",
            "| controller | QP [us/step] | compiled kernels [us/step] | (QP + kernels) / QP | "
            "all-in / QP |",
            "|---|---|---|---|---|",
        ]
        for r in floors:
            lines.append(
                f"| {r['controller']} | {1e3 * r['qp_ms_per_step']:.1f} | "
                f"{1e3 * r['kernels_ms_per_step']:.1f} | {r['floor_over_qp']:.2f} | "
                f"{r['all_in_over_qp']:.2f} |"
            )
    return [*lines, ""]


def kernels(d: dict) -> list[str]:
    lines = ["## Compiled kernels against the numpy code (best of 5)", ""]
    if d["rows"] is None:
        return lines + _no_reference()
    lines += [f"First calls (compile or cache load): {d['first_calls_s']:.1f} s", ""]
    lines += ["| kernel | numpy [us] | compiled [us] | speed-up |", "|---|---|---|---|"]
    for r in d["rows"]:
        t_old, t_new = r["numpy_us"], r["compiled_us"]
        lines.append(f"| {r['kernel']} | {t_old:.1f} | {t_new:.1f} | {t_old / t_new:.1f}x |")
    return [*lines, ""]


def osqp(d: dict) -> list[str]:
    ctrls = d["controllers"]
    lines = [
        f"## OSQP settings on the identical QP sequence (mixed, trials 0-{d['episodes'] - 1}, "
        f"eps {d['eps_abs']:g})",
        "",
        "Per solve: iterations mean / median / p95, CPU ms (update + solve), failed solves, "
        "median of max |u - u_current| over the plan.",
        "",
        "| variant | " + " | ".join(ctrls) + " |",
        "|---|" + "---|" * len(ctrls),
    ]
    for v, per in d["variants"].items():
        cells = []
        for c in ctrls:
            s = per[c]
            it = s["iterations"]
            cells.append(
                f"{it[0]:.1f} / {it[1]:.0f} / {it[2]:.0f}, {s['cpu_ms']:.3f} ms, "
                f"{s['failed']} failed, du {s['du']:.0e}"
            )
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def backends(d: dict) -> list[str]:
    lines = [
        f"## QP backends on the recorded QP sequences (mixed, trials 0-{d['episodes'] - 1}, "
        f"{d['qps']} QPs, 1 process)",
        "",
        "Per solve: CPU ms median / p95 of the backend's whole solve (daqp: condensing included;"
        " of it, DAQP's own update + solve), wall ms of the whole solve, iterations median / "
        "p95, relative cost gap to OSQP median / max (negative: lower cost), largest "
        "constraint violation, failed solves.",
        "",
        "| controller | backend | QPs | solve CPU median / p95 [ms] | DAQP part CPU [ms] |"
        " solve wall median / p95 [ms] | iterations median / p95 | cost gap median / max |"
        " max violation | failed |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in d["rows"]:
        dq = _pair(r["daqp_cpu_ms"]) if r["daqp_cpu_ms"] else "-"
        it, gap = r["iterations"], r["cost_gap"]
        lines.append(
            f"| {r['controller']} | {r['backend']} | {r['qps']} | {_pair(r['cpu_ms'])} | {dq} | "
            f"{_pair(r['wall_ms'])} | {it[0]:.0f} / {it[1]:.0f} | {gap[0]:.1e} / {gap[1]:.1e} | "
            f"{r['max_violation']:.1e} | {r['failed']} |"
        )
    return [*lines, ""]


def planner(d: dict) -> list[str]:
    return [
        "## Planner",
        "",
        f"Shortest path of the mixed scene at {d['resolution_m']} m: **{d['best_s']:.3f} s** "
        "(best of 3).",
        "",
    ]


def slsqp(d: dict) -> list[str]:
    lines = [
        f"## SQP-OSQP vs SLSQP (maxiter {d['slsqp_maxiter']}) on the same closed-loop "
        f"steps (~{d['states']} per controller, trial 0 of mixed)",
        "",
        "Cost gap = (J_sqp - J_slsqp) / J_slsqp of the exact nonlinear MPC cost; negative: "
        "SQP found the lower cost.",
        "",
        "| controller | SQP iters | SQP median [ms] | SLSQP median [ms] | speed-up |"
        " cost gap median | cost gap p90 | SQP better or equal |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in d["rows"]:
        sqp, nlp = r["sqp_median_ms"], r["slsqp_median_ms"]
        lines.append(
            f"| {r['controller']} | {r['sqp_iterations']} | {sqp:.2f} | {nlp:.1f} | "
            f"{nlp / sqp:.0f}x | {100 * r['gap_median']:+.2f}% | {100 * r['gap_p90']:+.2f}% | "
            f"{r['sqp_better_or_equal']}/{r['compared']} |"
        )
    return [*lines, ""]


def filter_(d: dict) -> list[str]:
    jobs, wall = d["jobs"], d["wall_s"]
    return [
        "## Filter study",
        "",
        f"`smfbench filter configs/filter.yaml` ({d['trials']} trials x "
        f"{d['noises']} noises x 2 filters x {d['steps']} steps, {jobs} jobs): "
        f"**{wall:.1f} s** wall; per step: SMF {d['smf_step_us']:.0f} us, UKF "
        f"{d['ukf_step_us']:.0f} us (predict + update), ratio SMF / UKF **{d['ratio']:.2f}**.",
        "",
        f"Core-seconds ({jobs} jobs x {wall:.1f} s = {jobs * wall:.0f}): SMF "
        f"{d['smf_core_s']:.1f}, UKF {d['ukf_core_s']:.1f}, other (noise, simulation, metrics, "
        f"workers) {d['other_core_s']:.1f}. With the SMF at {d['ratio_target']}x the UKF (the "
        f"ratio target) and the UKF as it is, the study would take "
        f"**{d['wall_at_target_s']:.1f} s** (target {d['target_s']:.0f} s).",
        "",
        *_filter_zono(d.get("zono")),
        *_filter_motion(d.get("motion")),
    ]


def _filter_motion(m: dict | None) -> list[str]:
    """The filter-motion study's step time of each filter (process noise scaling with motion)."""
    if m is None:
        return []
    per = m["step_us"]
    steps = ", ".join(f"{name} {us:.0f} us" for name, us in per.items())
    ratios = ", ".join(
        f"{name} / ukf **{per[name] / per['ukf']:.2f}**"
        for name in ("smf", "smf_zonotope")
        if name in per and "ukf" in per
    )
    return [
        "Under the motion model's process noise (`make filter-motion`'s study: "
        f"configs/filter_families.yaml, {m['trials']} trials x {m['noises']} noises; "
        f"{m['wall_s']:.1f} s wall): per step {steps}; {ratios}.",
        "",
    ]


def _filter_zono(z: dict | None) -> list[str]:
    """The filter study again with the zonotopic SMF: the three step times of one run."""
    if z is None:
        return []
    return [
        "The same study with the zonotopic SMF added (`smf_zonotope` of "
        f"configs/filter_families.yaml; {z['wall_s']:.1f} s wall): per step SMF "
        f"{z['smf_step_us']:.0f} us, zonotopic SMF {z['zono_step_us']:.0f} us, UKF "
        f"{z['ukf_step_us']:.0f} us; SMF / UKF **{z['smf_ratio']:.2f}**, zonotopic SMF / UKF "
        f"**{z['zono_ratio']:.2f}** (target {z['zono_ratio_target']:.0f}).",
        "",
    ]


def studies(d: dict) -> list[str]:
    jobs = d["jobs"]
    lines = []
    for s in d["studies"]:
        backend = s["backend"]
        lines += [
            f"## Navigation studies (mpc.qp_solver {backend})",
            "",
            "| config | trials | jobs | wall [s] | trials/s |",
            "|---|---|---|---|---|",
        ]
        for c in s["configs"]:
            lines.append(
                f"| {c['config']} | {c['trials']} | {jobs} | {c['wall_s']:.1f} | "
                f"{c['trials'] / c['wall_s']:.2f} |"
            )
        lines += [
            "",
            f"Full study (3 configs x 3 controllers, {backend}): **{s['total_s']:.1f} s** on "
            f"{jobs} jobs.",
            "",
        ]
        if "budget" in s:
            b = s["budget"]
            lines += [
                f"Core-seconds of the full study ({jobs} jobs x {b['wall_s']:.1f} s = "
                f"{jobs * b['wall_s']:.0f}): OSQP update + solve {b['solve_core_s']:.0f}, "
                f"estimator + QP build {b['around_core_s']:.0f}, other (simulation, planner, "
                f"logging, workers) {b['other_core_s']:.0f}. With estimator + build at "
                f"{b['ratio_target'] - 1:.1f}x the solve (the ratio target) the study would take "
                f"**{b['wall_at_target_s']:.0f} s**; with estimator + build free, "
                f"{b['wall_if_free_s']:.0f} s (target {b['target_s']:.0f} s).",
                "",
            ]
        if "mixed_per_step" in s:
            lines += [
                "Per-step means of the mixed study (medians over trials, ms):",
                "",
                "| controller | estimator | QP build | QP solve | ratio |",
                "|---|---|---|---|---|",
            ]
            for r in s["mixed_per_step"]:
                lines.append(
                    f"| {r['controller']} | {r['estimator_ms']:.3f} | {r['build_ms']:.3f} | "
                    f"{r['solve_ms']:.3f} | {r['ratio']:.2f} |"
                )
            lines.append("")
    return lines


def sweep(d: dict) -> list[str]:
    lines = [
        f"## Sweep of {d['per_point'] * len(d['probs'])} trials (outlier_prob = {d['probs']}, "
        "smf_mpc and ukf_mpc)",
        "",
        "| backend | wall [s] | main-process peak RSS [MiB] |",
        "|---|---|---|",
    ]
    for r in d["rows"]:
        lines.append(f"| {r['backend']} | {r['wall_s']:.1f} | {r['peak_rss_mib']:.0f} |")
    return [*lines, ""]


def maketest(d: dict) -> list[str]:
    return [
        "## make test (no CI variable)",
        "",
        f"**{d['wall_s']:.1f} s** wall, exit code {d['returncode']}; last line: `{d['last_line']}`",
        "",
    ]


FORMATTERS = {
    "steps": steps,
    "safety": safety,
    "tube": tube,
    "episode": episode,
    "hotspots": hotspots,
    "kernels": kernels,
    "osqp": osqp,
    "backends": backends,
    "planner": planner,
    "slsqp": slsqp,
    "filter": filter_,
    "studies": studies,
    "sweep": sweep,
    "test": maketest,
}


def targets(found: list[dict]) -> list[str]:
    """Every target measured, as a markdown table: met when value <= limit."""
    out = ["## Targets", "", "| target | measured | limit | |", "|---|---|---|---|"]
    for t in found:
        fmt, ok = t["fmt"], t["value"] <= t["limit"]
        value, limit = fmt.format(t["value"]), fmt.format(t["limit"])
        out.append(f"| {t['name']} | {value} | <= {limit} | {'met' if ok else 'not met'} |")
    return [*out, ""]


def render(run_dir: Path) -> str:
    """The report of the run stored in run_dir: its sections in the order they ran."""
    run = json.loads((run_dir / RUN_FILE).read_text())
    lines = header(run)
    found = []
    for name in run["sections"]:
        data = json.loads((run_dir / f"{name}.json").read_text())
        lines += FORMATTERS[name](data)
        found += data["targets"]
    return "\n".join(lines + targets(found)) + "\n"


def write(run_dir: Path) -> str:
    """Render the run in run_dir into last_run.md beside it; return the text."""
    text = render(run_dir)
    (run_dir.parent / "last_run.md").write_text(text)
    return text


if __name__ == "__main__":
    here = Path(__file__).resolve().parent
    print(write(Path(sys.argv[1]) if len(sys.argv) > 1 else here / "last_run"))
