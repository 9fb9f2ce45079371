"""The figures the docs type about stored studies: each recomputed here from the stored trials
(independently of the report's code) and required to be the one the doc states. A regenerated
study that moves a figure fails here until the doc says what is stored."""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path

import pandas as pd
import pytest
from scipy.stats import binomtest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
DOCS = ROOT / "docs"
BOUNDED = ("uniform", "bias", "drift", "adversarial")  # the doc's order; |e_i| <= b_i
Z = 1.959963984540054  # the 95% two-sided normal quantile


def _doc(name: str) -> str:
    """The doc's text with every run of white space one blank (sentences wrap)."""
    return " ".join((DOCS / name).read_text(encoding="utf-8").split())


def _stored(*paths: str):
    return pytest.mark.skipif(
        not all((RESULTS / p).exists() for p in paths), reason=f"{', '.join(paths)} not stored"
    )


@cache  # read once for the tests that share a map (none of them writes into the frames)
def _cells(study: str) -> dict[tuple[str, int], pd.DataFrame]:
    """{(measurement family, bound multiple): trials} over a stored map's cells; the multiple is
    the cell's bound over the family's smallest."""
    by_bound = {}
    for meta_path in sorted((RESULTS / study).glob("*/meta.json")):
        meas = json.loads(meta_path.read_text())["config"]["noise"]["measurement"]
        trials = pd.read_parquet(meta_path.parent / "trials.parquet")
        by_bound[(meas["type"], meas["bound"][0])] = trials
    smallest = {f: min(b for g, b in by_bound if g == f) for f, _ in by_bound}
    return {(f, round(b / smallest[f])): t for (f, b), t in by_bound.items()}


def _of(cells: dict, name: str, families=BOUNDED) -> pd.DataFrame:
    """One controller's trials over the cells of these families."""
    return pd.concat(
        [t[t["controller"] == name] for (f, _), t in cells.items() if f in families],
        ignore_index=True,
    )


def _count(rows: pd.DataFrame, outcome: str) -> int:
    return int((rows["outcome"] == outcome).sum())


def _collided_while_certified(rows: pd.DataFrame) -> int:
    """Collisions that came while still certified: no lapse, or the lapse after the end."""
    return _count(rows[~(rows["steps"] > rows["safety_lapse_step"])], "collision")


def _tally(rows: pd.DataFrame) -> str:
    """'collisions + exits / arrivals / trials with a lapse', as the doc's tables give them."""
    return (
        f"{_count(rows, 'collision')} + {_count(rows, 'out_of_bounds')} / "
        f"{_count(rows, 'reached')} / {int(rows['safety_lapse_step'].notna().sum())}"
    )


def _wilson_upper(k: int, n: int) -> float:
    """The Wilson score interval's 95% upper end for k events in n."""
    p, z2 = k / n, Z * Z
    centre = p + z2 / (2 * n)
    spread = Z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return (centre + spread) / (1 + z2 / n)


def _range(values) -> str:
    values = list(values)
    return f"{min(values)}-{max(values)}"


def _arrival_pct(cells: dict, name: str) -> str:
    pct = [
        round(100 * (t[t["controller"] == name]["outcome"] == "reached").mean())
        for (f, _), t in cells.items()
        if f in BOUNDED
    ]
    return _range(pct) + "%"


def _collision_cells(cells: dict, name: str) -> list[tuple[str, int, int]]:
    """(family, bound multiple, collisions) of the bounded cells where `name` collided, in the
    doc's order."""
    out = []
    for family, times in sorted(
        (c for c in cells if c[0] in BOUNDED), key=lambda c: (BOUNDED.index(c[0]), c[1])
    ):
        t = cells[(family, times)]
        if k := _count(t[t["controller"] == name], "collision"):
            out.append((family, times, k))
    return out


def _grouped(found: list[tuple[str, int, int]]) -> str:
    """'drift x3: 1; adversarial x2: 3, x3: 7'."""
    where: dict[str, list[str]] = {}
    for family, times, k in found:
        where.setdefault(family, []).append(f"x{times}: {k}")
    return "; ".join(f"{f} {', '.join(v)}" for f, v in where.items())


def _assert_stated(doc: str, stated: list[str]) -> None:
    for sentence in stated:
        assert sentence in doc, sentence


@_stored("ablation_mixed/trials.parquet")
def test_the_method_docs_open_loop_ablation_figure_is_the_stored_one():
    t = pd.read_parquet(RESULTS / "ablation_mixed" / "trials.parquet")
    rows = t[t["controller"] == "smf_open_loop"]
    _assert_stated(
        _doc("method.md"),
        [
            f"SMF-MPC reached the goal in {_count(rows, 'reached')} of {len(rows)} trials under "
            f"mixed noise ({_count(rows, 'out_of_bounds')} left the workspace; "
            "`results/ablation_mixed`, controller `smf_open_loop`)"
        ],
    )


@_stored("map_safety/map.json")
def test_the_safety_docs_stored_map_figures_are_the_stored_ones():
    """docs/safety.md's "The stored map" in short, over the 12 bounded cells and the 3 mixed."""
    cells = _cells("map_safety")
    assert sum(f in BOUNDED for f, _ in cells) == 12
    zono, zono_base = _of(cells, "smf_zono_mpc_safe"), _of(cells, "smf_zono_mpc")
    ell, ell_base = _of(cells, "smf_mpc_safe"), _of(cells, "smf_mpc")
    n = len(zono)
    zero_cells = sum(
        _count(t[t["controller"] == "smf_zono_mpc_safe"], "collision") == 0
        for (f, _), t in cells.items()
        if f in BOUNDED
    )
    assert _collided_while_certified(zono) == 0
    stated = [
        f"over the 12 bounded-noise cells ({n:,} episodes each)",
        f"`smf_zono_mpc_safe`: {_count(zono, 'collision')} collisions, "
        f"{_count(zono, 'out_of_bounds')} exits (Wilson 95% upper bound "
        f"{100 * _wilson_upper(_count(zono, 'collision'), n):.1f}%), against "
        f"{_count(zono_base, 'collision')} + {_count(zono_base, 'out_of_bounds')} of "
        f"`smf_zono_mpc`; 0 in {zero_cells} of the 12 cells, "
        + ", ".join(
            f"{k} under {f} x{x}" for f, x, k in _collision_cells(cells, "smf_zono_mpc_safe")
        )
        + f", every one after a lapse. Arrivals {_count(zono, 'reached'):,} against "
        f"{_count(zono_base, 'reached'):,}.",
    ]
    (where,) = [(f, x) for f, x, _ in _collision_cells(cells, "smf_mpc_safe")]
    t = cells[where]
    (hit,) = t[(t["controller"] == "smf_mpc_safe") & (t["outcome"] == "collision")].itertuples()
    lapse = int(hit.safety_lapse_step)
    stuck = [
        _count(t[t["controller"] == "smf_mpc_safe"], "reached")
        for (f, times), t in cells.items()
        if f in BOUNDED and times > 1
    ]
    stated += [
        f"`smf_mpc_safe`: {_count(ell, 'collision')} collision, {_count(ell, 'out_of_bounds')} "
        f"exits (upper bound {100 * _wilson_upper(_count(ell, 'collision'), n):.1f}%), against "
        f"{_count(ell_base, 'collision')} + {_count(ell_base, 'out_of_bounds')} of `smf_mpc`: in "
        f"{where[0]} x{where[1]}, trial {hit.trial}, at step {hit.steps}, {hit.steps - lapse} "
        f"steps after its first lapse ({hit.safety_uncertified} of them uncertified), "
        f"{round(-1000 * hit.min_clearance_m)} mm deep;",
        f"arrivals: {_count(ell, 'reached')} against {_count(ell_base, 'reached')}",
        f"cannot be certified: {_range(stuck)} of 100 at bound x2 and x3)",
    ]
    heuristic = {}  # name: (collisions, exits, its twin's collisions, exits, inside a certificate)
    for name in ("ukf_mpc_safe", "r_mpc_safe"):
        rows, base = _of(cells, name), _of(cells, name.removesuffix("_safe"))
        heuristic[name] = [
            _count(r, o) for r in (rows, base) for o in ("collision", "out_of_bounds")
        ]
        heuristic[name].append(_collided_while_certified(rows))
    u, r = heuristic["ukf_mpc_safe"], heuristic["r_mpc_safe"]
    stated.append(
        f"`ukf_mpc_safe` {u[0]} + {u[1]} (against {u[2]} + {u[3]}), {u[4]} of the {u[0]} inside "
        f'a "certificate" (the k-sigma box did not hold the truth); `r_mpc_safe` {r[0]} + {r[1]} '
        f"({r[2]} + {r[3]}), {r[4]} inside one."
    )
    mixed = {name: _of(cells, name, ("mixed",)) for name in ("smf_zono_mpc_safe", "smf_mpc_safe")}
    assert _collided_while_certified(mixed["smf_mpc_safe"]) == 0
    others = [
        _count(_of(cells, c, ("mixed",)), "collision") for c in ("ukf_mpc_safe", "r_mpc_safe")
    ]
    assert others == [0, 0]
    stated.append(
        f"0 collisions of `smf_zono_mpc_safe`, `ukf_mpc_safe` and `r_mpc_safe`, "
        f"{_count(mixed['smf_mpc_safe'], 'collision')} of `smf_mpc_safe` (after lapses; session "
        f"6: 6), in {len(mixed['smf_mpc_safe'])} episodes each"
    )
    assert _count(mixed["smf_zono_mpc_safe"], "collision") == 0
    overrides = [
        f"{_of(cells, c)['safety_overrides'].mean():.1f} (`{c}`)"
        for c in ("smf_zono_mpc_safe", "smf_mpc_safe", "ukf_mpc_safe", "r_mpc_safe")
    ]
    stated.append("Overrides per trial (bounded): " + ", ".join(overrides))
    at_start = {
        f: int((t[t["controller"] == "smf_mpc_safe"]["safety_lapse_step"] == 0).sum())
        for (f, times), t in cells.items()
        if times == 3
    }
    bounded_x3 = [at_start[f] for f in BOUNDED]
    stated.append(
        f"(under `additive` {min(bounded_x3)} to {max(bounded_x3)} of 100 trials of "
        f"`smf_mpc_safe` lapse at step 0 in each bounded bound-x3 cell of `results/map_safety`, "
        f"{at_start['mixed']} under mixed)"
    )
    _assert_stated(_doc("safety.md"), stated)


@_stored("map_safety_motion/map.json", "map_safety/map.json")
def test_the_safety_docs_motion_map_figures_are_the_stored_ones():
    """docs/safety.md's paragraph on the stored motion-noise map: arrival ranges, McNemar, the
    UKF preset's collisions, the additive map's lapses and collisions, skipped strips, the
    Wilson bounds of 0 collisions (the 0 collisions and lapses: test_stored_claims.py)."""
    motion, additive = _cells("map_safety_motion"), _cells("map_safety")
    motion = {c: t for c, t in motion.items() if c[0] in BOUNDED}
    assert len(motion) == 12
    n = 100 * len(motion)
    lapses = [
        int(t[t["controller"] == "smf_zono_mpc_safe"]["safety_lapse_step"].notna().sum())
        for (f, _), t in additive.items()
        if f in BOUNDED
    ]
    collisions = _count(_of(additive, "smf_zono_mpc_safe"), "collision")
    hit_cells = _grouped(_collision_cells(additive, "smf_zono_mpc_safe"))
    p_values = []
    for t in motion.values():
        safe = t[t["controller"] == "smf_zono_mpc_safe"].sort_values("trial")
        base = t[t["controller"] == "smf_zono_mpc"].sort_values("trial")
        a, b = safe["outcome"].to_numpy() == "reached", base["outcome"].to_numpy() == "reached"
        x, y = int((a & ~b).sum()), int((~a & b).sum())
        p_values.append(binomtest(x, x + y, 0.5).pvalue if x + y else 1.0)
    below = sum(p < 0.05 for p in p_values)
    ukf = [_count(t[t["controller"] == "ukf_mpc_safe"], "collision") for t in motion.values()]
    ukf = [k for k in ukf if k]
    skips = {
        name: [
            int(t[t["controller"] == name]["outliers_rejected"].sum())
            for (f, _), t in motion.items()
            if f == "adversarial"
        ]
        for name in ("smf_zono_mpc_safe", "smf_zono_mpc")
    }
    _assert_stated(
        _doc("safety.md"),
        [
            "Measured on the 12 bounded cells (uniform, bias, drift and adversarial at bound "
            f"x1-x3; {n:,} episodes per preset)",
            f"(Wilson upper bound {100 * _wilson_upper(0, 100):.1f}% per cell, "
            f"{100 * _wilson_upper(0, n):.2f}% over the {n:,})",
            f"has {_range(lapses)} lapsed trials per cell for `smf_zono_mpc_safe` and "
            f"{collisions} collisions ({hit_cells})",
            f"`smf_zono_mpc_safe` reaches the goal in {_arrival_pct(motion, 'smf_zono_mpc_safe')} "
            f"of a cell's trials against {_arrival_pct(motion, 'smf_zono_mpc')} for "
            f"`smf_zono_mpc` (exact McNemar p < 0.05 in {'each' if below == 12 else below} of "
            f"the 12 cells before Holm), `smf_mpc_safe` in {_arrival_pct(motion, 'smf_mpc_safe')} "
            f"against {_arrival_pct(motion, 'smf_mpc')}",
            f"`ukf_mpc_safe` collides in {len(ukf)} of those cells ({_range(ukf)} of 100)",
            f"({_range(skips['smf_zono_mpc_safe'])} per cell for `smf_zono_mpc_safe`, "
            f"{_range(skips['smf_zono_mpc'])} for `smf_zono_mpc`; none under any other bounded "
            "family, none for the ellipsoid",
        ],
    )
    ellipsoid = pd.concat(
        [t[t["controller"].isin(["smf_mpc", "smf_mpc_safe"])] for t in motion.values()]
    )
    assert (ellipsoid["outliers_rejected"] == 0).all()


@_stored("frontier_random/map.json")
def test_the_frontier_docs_episode_count_is_the_stored_one():
    metas = [json.loads(p.read_text()) for p in (RESULTS / "frontier_random").glob("*/meta.json")]
    trials = {m["trials"] for m in metas}
    episodes = sum(m["trials"] * len(m["controllers"]) for m in metas)
    assert len(trials) == 1
    _assert_stated(
        _doc("frontier.md"), [f"{trials.pop()} trials per point ({episodes:,} episodes)"]
    )


@_stored("map_random/map.json", "frontier_random_tube")
def test_the_tube_docs_no_collision_claim_holds_on_the_stored_random_noise_studies():
    """docs/tube.md: "The random-noise studies say the tube neither collides nor exits"."""
    assert "The random-noise studies say the tube neither collides nor exits" in _doc("tube.md")
    seen = 0
    for study in ("map_random", "frontier_random_tube"):
        for path in (RESULTS / study).glob("*/trials.parquet"):
            t = pd.read_parquet(path)
            rows = t[t["controller"].isin(["smf_tube_mpc", "smf_tube_mpc_safe"])]
            assert not rows["outcome"].isin(["collision", "out_of_bounds"]).any(), study
            seen += len(rows)
    assert seen > 0


@_stored("map_safety/map.json")
def test_the_safety_docs_rest_steps_table_holds_the_stored_default_column():
    """docs/safety.md's re-measured rest_steps table: its default's column (rest_steps 1) is the
    stored map's trials 0-19 of smf_zono_mpc_safe (the other columns are runs it names)."""
    cells = _cells("map_safety")
    doc = _doc("safety.md")
    for family in ("bias", "adversarial"):
        for times in (1, 2, 3):
            t = cells[(family, times)]
            g = t[(t["controller"] == "smf_zono_mpc_safe") & (t["trial"] < 20)]
            default = (
                f"{_count(g, 'reached')} / {_count(g, 'collision')} + "
                f"{_count(g, 'out_of_bounds')} / {g['safety_overrides'].sum() / len(g):.2f} / "
                f"{int(g['safety_lapse_step'].notna().sum())}"
            )
            row = f"| {family} x{times} | "
            assert doc.count(row) == 1, row
            columns = doc.split(row, 1)[1].split(" | ")  # rest_steps 0, 1, 5
            assert columns[1] == default, (family, times, default, columns[:3])


@_stored("map_safety/map.json")
def test_the_safety_docs_hold_table_note_gives_the_stored_defaults():
    """docs/safety.md's note under the hold's table (the stored map's trials 0-19 of the defaults
    in the bounded cells) and the default's row of session 7's table (the stored map's drift and
    adversarial cells at x2 and x3): collisions + exits / arrivals / trials with a lapse."""
    cells = _cells("map_safety")

    def first_20(name: str, bounds: tuple[int, ...]) -> pd.DataFrame:
        rows = pd.concat([t for (f, x), t in cells.items() if f in BOUNDED and x in bounds])
        return rows[(rows["controller"] == name) & (rows["trial"] < 20)]

    zono, ell = (_tally(first_20(n, (2, 3))) for n in ("smf_zono_mpc_safe", "smf_mpc_safe"))
    lapse_cells = pd.concat(
        [t for (f, x), t in cells.items() if f in ("drift", "adversarial") and x > 1]
    )
    session_7 = _tally(lapse_cells[lapse_cells["controller"] == "smf_zono_mpc_safe"])
    narrow = [first_20(n, (1,)) for n in ("smf_zono_mpc_safe", "smf_mpc_safe")]
    assert [_count(g, "collision") for g in narrow] == [0, 0]
    _assert_stated(
        _doc("safety.md"),
        [
            f"the same trials 0-19 of the defaults give {zono} and {ell} in the bound x2 and x3 "
            f"cells, and at bound x1 0 collisions of either and arrivals "
            f"{_count(narrow[0], 'reached')} and {_count(narrow[1], 'reached')} of "
            f"{len(narrow[0])}.)",
            "| **in a lapse, the candidate whose tube is least violated (`uncertified: widest`, "
            f"the default)** | **{session_7}** |",
        ],
    )


@_stored("frontier_random_certified/certify.json")
def test_the_statistics_docs_certified_run_certified_more_than_planned_at_310_trials_each():
    """docs/statistics.md: the stored certified run "certified many more" points than the plan's
    expected count (its cost table, test_statistics_doc.py), "and each costs 310 trials"."""
    doc = _doc("statistics.md")
    planned = int(doc.split("points certified in at least half the runs: ", 1)[1].split(";")[0])
    points = json.loads((RESULTS / "frontier_random_certified" / "certify.json").read_text())
    certified = [p for p in points["points"] if p["decision"] == "certified"]
    assert "certified many more, and each costs 310 trials" in doc
    assert len(certified) >= 2 * planned, (len(certified), planned)
    assert {p["trials"] for p in certified} == {310}


@_stored("map_safety/map.json")
def test_the_safety_docs_stored_map_size_and_wall_time_are_its_records():
    spec = json.loads((RESULTS / "map_safety" / "map.json").read_text())
    metas = [json.loads(p.read_text()) for p in (RESULTS / "map_safety").glob("*/meta.json")]
    (trials,) = {m["trials"] for m in metas}
    (controllers,) = {len(m["controllers"]) for m in metas}
    minutes, seconds = divmod(round(spec["wall_time_s"]), 60)
    _assert_stated(
        _doc("safety.md"),
        [
            f"{len(metas) * controllers * trials:,} episodes ({len(metas)} cells x {controllers} "
            f"controllers x {trials} trials), {minutes} min {seconds} s on {spec['jobs']} cores"
        ],
    )
