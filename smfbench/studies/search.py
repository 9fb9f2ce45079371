"""One falsification search: an optimizer over bounded noise sequences, a budget in episodes.

The robustness of an episode is the least true clearance over it (studies/falsify.py
docstring, docs/falsify.md): negative means a collision (or an exit, by its distance outside
the workspace). Each candidate is a parameter vector of sim/sequences.SequenceSpace, decoded to
(w, e) and applied by the episode loop as it is; the budget counts episodes and is cut exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from smfbench.config import NavigationConfig
from smfbench.mpc.controllers import Controller
from smfbench.sim.sequences import SequenceSpace, admissible
from smfbench.store.summary import UNSAFE_OUTCOMES

OPTIMIZERS = ("cma", "random")
SPECS = ("clear", "clear_and_goal")
SEARCH_KEY = 0xFA151F  # the falsifier's branch of the config's seed: SeedSequence spawn key


@dataclass(frozen=True)
class SearchOptions:
    """How every search of a falsification runs (the same for every controller)."""

    budget: int = 300  # episodes per search
    segments: int = 10  # constant pieces per noise component over the episode
    reach: float = 1.5  # the parameters' half-width (> 1: faces and vertices reachable)
    sigma0: float = 0.5  # CMA-ES: initial step size as a share of reach
    spec: str = "clear"  # "clear": always clear; "clear_and_goal": ... and eventually at the goal


def search_seed(seed: int, scene: int, run: int) -> np.random.SeedSequence:
    """The seed of run `run` on scene `scene`: the same for every controller and setting."""
    return np.random.SeedSequence(seed, spawn_key=(SEARCH_KEY, scene, run))


def clearance_trace(positions: np.ndarray, cfg: NavigationConfig) -> np.ndarray:
    """Per step (n,): min(clearance of the vehicle disc from every obstacle, signed distance of
    the position inside the workspace), m; negative exactly where classify() ends an episode
    with a collision or an exit."""
    from smfbench.studies.episode import true_clearance

    sc = cfg.scene
    p = np.asarray(positions, float).reshape(-1, 2)
    obstacles = np.asarray(sc.obstacles, float).reshape(-1, 3)
    clear = true_clearance(p, obstacles, sc.vehicle_radius)
    (x0, x1), (y0, y1) = sc.workspace
    inside = np.minimum.reduce([p[:, 0] - x0, x1 - p[:, 0], p[:, 1] - y0, y1 - p[:, 1]])
    return np.minimum(clear, inside)


def goal_robustness(positions: np.ndarray, cfg: NavigationConfig) -> float:
    """Robustness of "eventually at the goal": max over steps of tolerance - distance, m."""
    p = np.asarray(positions, float).reshape(-1, 2)
    d = np.linalg.norm(p - np.asarray(cfg.scene.goal, float), axis=1)
    return float(np.max(cfg.scene.goal_tolerance - d))


@dataclass
class Evaluation:
    """One episode of a search: its robustness, that while certified, outcome and lapse."""

    robustness_m: float  # of the search's specification over the whole episode
    cert_robustness_m: float  # "always clear" over the steps before a lapse (all if none)
    outcome: str
    steps: int
    lapse_step: int | None

    @property
    def collided(self) -> bool:
        """A collision or an exit somewhere in the episode."""
        return self.outcome in UNSAFE_OUTCOMES

    @property
    def violated_before_lapse(self) -> bool:
        """A collision or an exit while a certificate covered the step (a failed proof for a
        guaranteed set behind the safety filter)."""
        return self.cert_robustness_m < 0.0


def evaluate(
    tcfg: NavigationConfig,
    ctrl: Controller,
    scene: int,
    path,
    space: SequenceSpace,
    z: np.ndarray,
    spec: str = "clear",
) -> tuple[Evaluation, np.ndarray, np.ndarray]:
    """Run the candidate z on scene `scene` (its drawn config tcfg and path): (evaluation, w, e)."""
    from smfbench.studies.episode import run_episode

    w, e = space.decode(z)
    if not admissible(w, e, space.b_w, space.b_e):  # by construction; checked on what runs
        raise AssertionError("a decoded sequence left its bounds")
    rec, _, log = run_episode(tcfg, ctrl, scene, path, noise=(w, e))
    return evaluation_of(rec, np.asarray(log.true)[:, :2], tcfg, spec), w, e


def evaluation_of(rec: dict, positions: np.ndarray, tcfg: NavigationConfig, spec: str):
    """The Evaluation of an episode's record and true positions (n, 2)."""
    trace = clearance_trace(positions, tcfg)
    rho = float(trace.min())
    if spec == "clear_and_goal":
        rho = min(rho, goal_robustness(positions, tcfg))
    lapse = rec.get("safety_lapse_step")
    lapse = (
        None if lapse is None or (isinstance(lapse, float) and math.isnan(lapse)) else int(lapse)
    )
    cert = trace if lapse is None else trace[: lapse + 1]
    return Evaluation(rho, float(cert.min()), str(rec["outcome"]), int(rec["steps"]), lapse)


class RandomSearch:
    """Uniform random search over the parameter box: the baseline of the same budget."""

    def __init__(self, space: SequenceSpace, seed: np.random.SeedSequence, sigma0: float) -> None:
        self.space = space
        self.rng = np.random.default_rng(seed)

    def ask(self, left: int) -> list[np.ndarray]:
        return [self.space.sample(self.rng)]

    def tell(self, zs: list[np.ndarray], values: list[float]) -> None:
        pass


class CMASearch:
    """CMA-ES (pycma) over the parameter box, seeded; a partial last generation is not told."""

    def __init__(self, space: SequenceSpace, seed: np.random.SeedSequence, sigma0: float) -> None:
        import cma

        lo, hi = space.bounds
        cma_seed = int(seed.generate_state(1)[0]) % (2**31 - 1) + 1  # 0 would mean the clock
        opts = {
            "bounds": [lo.tolist(), hi.tolist()],
            "seed": cma_seed,
            "verbose": -9,
            "maxfevals": math.inf,
            "verb_log": 0,
            "verb_disp": 0,
        }
        self.es = cma.CMAEvolutionStrategy(np.zeros(space.dim), sigma0 * space.reach, opts)

    def ask(self, left: int) -> list[np.ndarray]:
        return [np.asarray(z, float) for z in self.es.ask()][:left]

    def tell(self, zs: list[np.ndarray], values: list[float]) -> None:
        if len(zs) == self.es.popsize:
            self.es.tell(zs, values)


def make_optimizer(name: str, space: SequenceSpace, seed, sigma0: float):
    """The optimizer `name` of OPTIMIZERS."""
    kinds = {"cma": CMASearch, "random": RandomSearch}
    return kinds[name](space, seed, sigma0)


@dataclass
class SearchOutcome:
    """What one search found: every evaluation, the worst candidate and its applied noise."""

    evaluations: list[Evaluation] = field(default_factory=list)
    worst: int = -1  # index of the least robust evaluation
    worst_z: np.ndarray | None = None
    worst_w: np.ndarray | None = None
    worst_e: np.ndarray | None = None


def run_search(
    tcfg: NavigationConfig,
    ctrl: Controller,
    scene: int,
    path,
    space: SequenceSpace,
    optimizer: str,
    seed: np.random.SeedSequence,
    opts: SearchOptions,
    claim_violated,
) -> SearchOutcome:
    """Minimise the robustness over `opts.budget` episodes at most; stop early at the first
    evaluation that violates the controller's claim (`claim_violated(ev)`)."""
    opt = make_optimizer(optimizer, space, seed, opts.sigma0)
    out = SearchOutcome()
    done = False
    while len(out.evaluations) < opts.budget and not done:
        zs = opt.ask(opts.budget - len(out.evaluations))
        values = []
        for z in zs:
            ev, w, e = evaluate(tcfg, ctrl, scene, path, space, z, opts.spec)
            out.evaluations.append(ev)
            values.append(ev.robustness_m)
            if out.worst < 0 or ev.robustness_m < out.evaluations[out.worst].robustness_m:
                out.worst = len(out.evaluations) - 1
                out.worst_z, out.worst_w, out.worst_e = np.asarray(z, float), w, e
            if claim_violated(ev):
                done = True
                break
        if not done:
            opt.tell(zs, values)
    return out
