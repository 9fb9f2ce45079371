"""The scenario schema (pydantic): every key a study config may hold, its type, default and the
cross-field checks; unknown keys are errors."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)

from smfbench.names import safe_component

PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
PosInt = Annotated[int, Field(gt=0)]
Vec4NonNeg = tuple[NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat]
Vec5NonNeg = tuple[NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat]
# a study's `name` is its default folder under results/: one safe path component (names.py)
FolderName = Annotated[str, AfterValidator(safe_component)]

DEFAULT_PROCESS_BOUND = (0.01, 0.01, 0.005, 0.02)
DEFAULT_MEASUREMENT_BOUND = (0.10, 0.10, 0.05, 0.10)
# the motion model's eps bounds (eps_s, eps_psi, eps_delta, eps_a, eps_v): sim/motion.py
DEFAULT_MOTION_BOUND = (0.1, 0.1, 0.025, 0.2, 0.2)
DEFAULT_FILTERS = ("smf", "ukf")  # a filter study's filters unless told: the SMF and the UKF


class Strict(BaseModel):
    """Base: unknown keys are errors, values are immutable once validated."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class ModelParams(Strict):
    """Kinematic bicycle parameters and input/state bounds (DESIGN.md section 1)."""

    dt: PosFloat = 0.1
    wheelbase: PosFloat = 0.5
    delta_max: PosFloat = 0.5
    accel_max: PosFloat = 1.0
    v_min: NonNegFloat = 0.0
    v_max: PosFloat = 1.5
    delta_rate_max: PosFloat = 0.1

    @model_validator(mode="after")
    def _speed_range(self) -> ModelParams:
        if self.v_min >= self.v_max:
            raise ValueError("v_min must be below v_max")
        return self


NoiseType = Literal[
    "none", "gaussian", "uniform", "mixed", "bias", "drift", "adversarial", "recorded"
]


class NoiseChannel(Strict):
    """One noise channel: type, per-component bound and the family's parameters (DESIGN.md 2)."""

    type: NoiseType = "gaussian"
    bound: Vec4NonNeg
    outlier_prob: Annotated[float, Field(ge=0, le=1)] = 0.0
    outlier_scale: tuple[NonNegFloat, NonNegFloat] = (3.0, 5.0)
    bias_fraction: Annotated[float, Field(ge=0, le=1)] = 0.8
    correlation_time_s: PosFloat = 2.0
    file: str | None = None  # recorded: an .npz of sequences (sim/noise.py, docs/falsify.md)
    # process channel only: `additive` x+ = f(x, u) + w (bounded by `bound`), `motion` the
    # odometry noise eps (bounded by `motion_bound`) that vanishes at rest (sim/motion.py)
    model: Literal["additive", "motion"] = "additive"
    motion_bound: Vec5NonNeg = DEFAULT_MOTION_BOUND

    @model_validator(mode="after")
    def _scale_order(self) -> NoiseChannel:
        lo, hi = self.outlier_scale
        if lo > hi:
            raise ValueError("outlier_scale must be [low, high] with low <= high")
        if self.type == "recorded" and not self.file:
            raise ValueError("type recorded needs a file: an .npz of sequences (docs/falsify.md)")
        if self.file is not None and self.type != "recorded":
            raise ValueError(f"file is only read by type recorded (this channel is {self.type})")
        return self


class NoiseParams(Strict):
    """Process and measurement noise channels."""

    process: NoiseChannel = NoiseChannel(bound=DEFAULT_PROCESS_BOUND)
    measurement: NoiseChannel = NoiseChannel(bound=DEFAULT_MEASUREMENT_BOUND, outlier_prob=0.05)

    @model_validator(mode="after")
    def _adversarial_measurement_only(self) -> NoiseParams:
        if self.process.type == "adversarial":
            raise ValueError("noise.process.type: adversarial is a measurement-channel family only")
        if self.measurement.model != "additive":
            raise ValueError("noise.measurement.model: motion is a process-channel model only")
        if self.process.model == "motion" and self.process.motion_bound[3] >= 1.0:
            raise ValueError(
                "noise.process.motion_bound[3] (eps_a) must be below 1: a brake with a relative "
                "error of 100% or more could accelerate"
            )
        return self


def check_motion_steering(noise: NoiseParams, model: ModelParams) -> None:
    """Under `motion`, delta_max + b_delta < pi/2 (tan(delta + eps_delta) stays finite)."""
    if noise.process.model == "motion" and (
        model.delta_max + noise.process.motion_bound[2] >= 0.5 * math.pi
    ):
        raise ValueError(
            "noise.process.motion_bound[2] (eps_delta): model.delta_max + eps_delta must stay "
            "below pi/2"
        )


class SMFParams(Strict):
    """Set-membership filter options (DESIGN.md section 3)."""

    minkowski: Literal["volume", "trace"] = "volume"
    measurement_update: Literal["sequential", "fusion"] = "sequential"
    tighten: bool = True
    reset_after: PosInt = 5
    outliers: Literal["reset", "omne"] = "reset"
    omne_window: PosInt = 5
    representation: Literal["ellipsoid", "zonotope"] = "ellipsoid"
    zonotope_order: Annotated[float, Field(ge=1, le=50, allow_inf_nan=False)] = 4.0
    zonotope_reduction: Literal["girard", "combastel"] = "girard"
    zonotope_strip: Literal["hull", "frad"] = "hull"


class UKFParams(Strict):
    """Scaled unscented transform parameters and what the UKF is told (DESIGN.md section 4)."""

    alpha: Annotated[float, Field(gt=0, le=1)] = 0.5
    beta: NonNegFloat = 2.0
    kappa: Finite = 0.0
    noise: Literal["exact", "nominal"] = "exact"
    noise_scale: PosFloat = 1.0
    gate: Literal["none", "chi2"] = "none"
    gate_prob: Annotated[float, Field(gt=0, lt=1)] = 0.999


def merged_params(base: Strict, override: dict | None, where: str) -> Strict:
    """`base` (SMFParams or UKFParams) with a partial override validated; errors name `where`."""
    if not override:
        return base
    cls = type(base)
    for key in override:
        if key not in cls.model_fields:
            raise ValueError(f"{where}.{key}: unknown key (known: {', '.join(cls.model_fields)})")
    try:
        return cls.model_validate({**base.model_dump(), **override})
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(p) for p in first["loc"])
        msg = first["msg"].removeprefix("Value error, ")
        raise ValueError(f"{where}.{loc}: {msg}") from None


class FilterEntry(Strict):
    """One filter of the filter study: a name, its estimator and partial smf/ukf overrides."""

    name: str
    estimator: str  # smf, ukf or an smfbench.estimators plugin (checked before the study runs)
    smf: dict[str, Any] | None = None
    ukf: dict[str, Any] | None = None


class Phase(Strict):
    """A phase of the filter study's inputs: delta = offset + amp sin(2 pi j / period), a const."""

    steps: tuple[PosInt, PosInt]
    delta_offset: Finite = 0.0
    delta_amplitude: Finite = 0.0
    delta_period: PosFloat = 20.0
    accel: Finite = 0.0


class FilterConfig(Strict):
    """The filter study: open-loop manoeuvre, SMF vs UKF under several noise types."""

    name: FolderName = "filter"
    seed: Annotated[int, Field(ge=0)] = 2026
    trials: PosInt = 100
    steps: PosInt = 200
    start: tuple[Finite, Finite, Finite, Finite] = (0.0, 0.0, 0.0, 1.0)
    noise_types: list[NoiseType] = [
        "gaussian",
        "uniform",
        "mixed",
    ]
    process_type: NoiseType | None = None  # None: the process channel takes each noise type too
    model: ModelParams = ModelParams()
    noise: NoiseParams = NoiseParams()
    smf: SMFParams = SMFParams()
    ukf: UKFParams = UKFParams()
    filters: list[str | FilterEntry] = list(DEFAULT_FILTERS)  # estimator names or entries
    phases: list[Phase]

    @model_validator(mode="after")
    def _phases_cover_steps(self) -> FilterConfig:
        expected = 1
        for i, ph in enumerate(self.phases):
            first, last = ph.steps
            if first != expected or last < first:
                raise ValueError(
                    f"phases[{i}].steps must start at step {expected} and not run backwards"
                )
            expected = last + 1
        if expected - 1 != self.steps:
            raise ValueError(f"phases cover steps 1..{expected - 1}, but steps = {self.steps}")
        if not self.noise_types:
            raise ValueError("noise_types must not be empty")
        if "adversarial" in self.noise_types or self.process_type == "adversarial":
            raise ValueError(
                "noise_types: adversarial depends on the obstacles, so it exists only in "
                "navigation studies"
            )
        if "recorded" in self.noise_types or self.process_type == "recorded":
            raise ValueError(
                "noise_types: recorded sequences belong to a navigation study's scenes (a "
                "falsification's counterexamples), not to the filter study"
            )
        check_motion_steering(self.noise, self.model)
        if not self.filters:
            raise ValueError("filters must not be empty")
        names = []
        for i, f in enumerate(self.filters):
            if isinstance(f, FilterEntry):
                merged_params(self.smf, f.smf, f"filters[{i}].smf")
                merged_params(self.ukf, f.ukf, f"filters[{i}].ukf")
            names.append(f if isinstance(f, str) else f.name)
        if len(set(names)) != len(names):
            raise ValueError(f"filter names must be unique, got {names}")
        return self

    def filter_entries(self) -> list[tuple[str, str, SMFParams, UKFParams]]:
        """Every filter as (name, estimator, its SMF params, its UKF params)."""
        out = []
        for i, f in enumerate(self.filters):
            if isinstance(f, str):
                out.append((f, f, self.smf, self.ukf))
            else:
                smf = merged_params(self.smf, f.smf, f"filters[{i}].smf")
                ukf = merged_params(self.ukf, f.ukf, f"filters[{i}].ukf")
                out.append((f.name, f.estimator, smf, ukf))
        return out


Range = tuple[Finite, Finite]
NonNegInt = Annotated[int, Field(ge=0)]


def _ordered(pair: tuple[float, float], name: str) -> None:
    if pair[0] > pair[1]:
        raise ValueError(f"{name} must be [low, high] with low <= high")


class RandomDisks(Strict):
    """Scene family: `count` disks drawn uniformly in `area` (default: the workspace)."""

    kind: Literal["random_disks"]
    count: NonNegInt = 5
    radius: tuple[PosFloat, PosFloat] = (0.3, 0.7)
    area: tuple[Range, Range] | None = None
    min_gap: NonNegFloat = 0.5
    free_margin: NonNegFloat = 0.2
    placement: Literal["fixed", "random"] = "fixed"
    min_start_goal: PosFloat = 8.0
    max_draws: PosInt = 200

    @model_validator(mode="after")
    def _ranges(self) -> RandomDisks:
        _ordered(self.radius, "radius")
        if self.area is not None:
            (x0, x1), (y0, y1) = self.area
            if not (x0 < x1 and y0 < y1):
                raise ValueError("area must be [[xmin, xmax], [ymin, ymax]] with min < max")
        return self


class GapScene(Strict):
    """Scene family: two disks leaving a gap of `width` m across the direct path, plus clutter."""

    kind: Literal["gap"]
    width: PosFloat = 1.4
    radius: PosFloat = 0.6
    position: tuple[Annotated[float, Field(gt=0, lt=1)], Annotated[float, Field(gt=0, lt=1)]] = (
        0.4,
        0.6,
    )
    offset: Range = (0.0, 0.0)
    clutter: NonNegInt = 0
    clutter_radius: tuple[PosFloat, PosFloat] = (0.3, 0.6)
    min_gap: NonNegFloat = 0.5
    free_margin: NonNegFloat = 0.2
    max_draws: PosInt = 200

    @model_validator(mode="after")
    def _ranges(self) -> GapScene:
        _ordered(self.position, "position")
        _ordered(self.offset, "offset")
        _ordered(self.clutter_radius, "clutter_radius")
        if max(abs(self.offset[0]), abs(self.offset[1])) > self.width / 2:
            raise ValueError("offset must stay within width / 2: the direct path crosses the gap")
        return self


SceneGenerator = Annotated[RandomDisks | GapScene, Field(discriminator="kind")]


class Scene(Strict):
    """The navigation scene (DESIGN.md section 6); units m, rad, s."""

    start: tuple[Finite, Finite, Finite, Finite] = (0.0, 0.0, math.pi / 4, 0.0)
    goal: tuple[Finite, Finite] = (10.0, 10.0)
    goal_tolerance: PosFloat = 0.3
    workspace: tuple[tuple[Finite, Finite], tuple[Finite, Finite]] = ((-1.0, 11.0), (-1.0, 11.0))
    vehicle_radius: PosFloat = 0.3
    safety_margin: NonNegFloat = 0.2
    max_time_s: PosFloat = 40.0
    obstacles: list[tuple[Finite, Finite, PosFloat]] = [
        (2.5, 2.9, 0.5),
        (4.6, 4.1, 0.5),
        (5.5, 7.0, 0.6),
        (7.8, 7.2, 0.5),
        (9.0, 9.5, 0.4),
    ]
    waypoints: list[tuple[Finite, Finite]] | None = None
    planner_resolution: PosFloat = 0.05
    generator: SceneGenerator | None = None

    @model_validator(mode="after")
    def _points_are_free(self) -> Scene:
        (x0, x1), (y0, y1) = self.workspace
        if not (x0 < x1 and y0 < y1):
            raise ValueError("workspace must be [[xmin, xmax], [ymin, ymax]] with min < max")
        if self.generator is not None and self.waypoints:
            raise ValueError("waypoints fit one fixed scene: leave them out with a generator")
        for label, p in (("start", self.start[:2]), ("goal", self.goal)):
            if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
                raise ValueError(f"{label} {list(p)} lies outside the workspace")
            for j, (ox, oy, r) in enumerate(self.obstacles if self.generator is None else []):
                if math.hypot(p[0] - ox, p[1] - oy) < r + self.vehicle_radius:
                    raise ValueError(
                        f"{label} {list(p)} lies inside obstacles[{j}] "
                        f"(radius {r} plus vehicle radius {self.vehicle_radius})"
                    )
        fixed = getattr(self.generator, "placement", "fixed") == "fixed"
        gap = math.hypot(self.goal[0] - self.start[0], self.goal[1] - self.start[1])
        if fixed and gap <= self.goal_tolerance:
            raise ValueError(
                f"goal {list(self.goal)} lies within goal_tolerance {self.goal_tolerance} of the "
                f"start {list(self.start[:2])}: there is nothing to navigate"
            )
        return self


class MPCParams(Strict):
    """The SQP-linearised MPC shared by every controller (DESIGN.md section 5)."""

    horizon: PosInt = 20
    control_horizon: PosInt = 10
    sqp_iterations: PosInt = 1
    Q: Vec4NonNeg = (10.0, 10.0, 1.0, 1.0)
    R: tuple[NonNegFloat, NonNegFloat] = (0.1, 0.1)
    Rd: tuple[NonNegFloat, NonNegFloat] = (1.0, 0.1)
    terminal_factor: NonNegFloat = 5.0
    slack_linear: NonNegFloat = 1000.0
    slack_quadratic: NonNegFloat = 1000.0
    v_ref: PosFloat = 1.0
    decel: PosFloat = 0.5
    solver: Literal["sqp", "slsqp"] = "sqp"
    qp_solver: str = "osqp"
    eps_abs: PosFloat = 1e-4
    eps_rel: PosFloat = 1e-4
    max_iter: PosInt = 4000
    slsqp_maxiter: PosInt = 500
    margin_scale: PosFloat = 1.0  # every controller's own margin times this (issue 20)
    # the workspace edges as constraints of every controller's MPC, tightened like an obstacle
    # (a controller's own workspace_constraint overrides it; docs/tube.md)
    workspace_constraint: bool = False
    tube_stages: PosInt = 5  # margin: tube: the stages the tube grows over (j*), then held
    # replan: a controller's reference re-planned with its margin as inflation after this long
    # with an obstacle slack active or crawling (docs/tube.md)
    replan_after_s: PosFloat = 2.0
    crawl_speed: NonNegFloat = 0.1  # m/s: slower than this counts as crawling

    @model_validator(mode="after")
    def _horizons(self) -> MPCParams:
        if self.control_horizon > self.horizon:
            raise ValueError("control_horizon must not exceed horizon")
        return self


class ControllerSpec(Strict):
    """A controller = {estimator, margin, risk}; `preset` fills the fields left out."""

    name: str
    preset: str | None = None  # a built-in preset or one of the smfbench.controllers group
    estimator: str | None = None  # smf, ukf or an smfbench.estimators plugin (docs/plugins.md)
    margin: Literal["support", "sigma", "constant", "tube", "none"] | None = None
    risk: bool | None = None
    propagation: Literal["open_loop", "frozen"] | None = None
    kappa_sigma: PosFloat | None = None
    margin_constant: NonNegFloat | None = None
    risk_weight: NonNegFloat | None = None
    risk_gamma: NonNegFloat | None = None
    risk_eps: PosFloat | None = None
    margin_scale: PosFloat | None = None  # None: mpc.margin_scale
    safety: Literal["none", "backup"] | None = None  # the predictive safety filter (safety:)
    workspace_constraint: bool | None = None  # None: mpc.workspace_constraint
    replan: bool | None = None  # re-plan the reference when blocked (docs/tube.md)
    smf: dict[str, Any] | None = None  # partial override of the study's smf: section
    ukf: dict[str, Any] | None = None  # partial override of the study's ukf: section


class SafetyParams(Strict):
    """The predictive safety filter of the controllers with `safety: backup` (docs/safety.md).

    The backup brakes at the full rate to nominal rest (a = clip(-v/dt, -a_max, a_max) of the
    nominal speed; near a threat to the hold's backing-away speed), the steering returned towards
    0 at the rate limit, then holds for `rest_steps` steps; the certificate propagates the
    estimate's set through the candidate input and the whole backup and demands every position
    set clear of every obstacle and inside the workspace. `choice`, `reverse_speed` and the
    `hold_*` keys choose the input that replaces an uncertified one (docs/safety.md).
    """

    rest_steps: Annotated[int, Field(ge=0)] = 1  # steps at rest certified after the nominal stop
    max_backup_steps: PosInt = 60  # the backup's length is capped here (braking + rest)
    margin_m: NonNegFloat = 0.0  # clearance the certificate demands beyond vehicle + obstacle, m
    order: Annotated[float, Field(ge=1, le=50, allow_inf_nan=False)] = 4.0  # generators / dim
    kappa_sigma: PosFloat = 3.0  # UKF-based controllers: the k-sigma box certified (heuristic)
    choice: Literal["widest", "brake"] = "widest"  # the override (docs/safety.md)
    reverse_speed: NonNegFloat = 0.5  # "widest": the candidates' nominal speed floor is -this, m/s
    hold_backup: Literal["target", "rest"] = "target"  # the hold's backup ends at its target speed
    hold_range_m: NonNegFloat = 0.5  # the hold backs away from a threat nearer than this, m
    hold_retreat: NonNegFloat = 0.1  # ... with every state of the set at this speed or more, m/s
    # with no candidate certified: the one whose tube is least violated, or the hold's first
    uncertified: Literal["widest", "preferred"] = "widest"


class NavigationConfig(Strict):
    """A navigation study: one scene and noise, several controllers, many trials."""

    name: FolderName = "scenario"
    seed: Annotated[int, Field(ge=0)] = 2026
    trials: PosInt = 100
    model: ModelParams = ModelParams()
    noise: NoiseParams = NoiseParams()
    smf: SMFParams = SMFParams()
    ukf: UKFParams = UKFParams()
    scene: Scene = Scene()
    mpc: MPCParams = MPCParams()
    safety: SafetyParams = SafetyParams()
    controllers: list[str | ControllerSpec] = ["smf_mpc", "ukf_mpc", "r_mpc"]

    @model_validator(mode="after")
    def _controller_names(self) -> NavigationConfig:
        check_motion_steering(self.noise, self.model)
        names = [c if isinstance(c, str) else c.name for c in self.controllers]
        if not names:
            raise ValueError("controllers must not be empty")
        if len(set(names)) != len(names):
            raise ValueError(f"controller names must be unique, got {names}")
        for i, c in enumerate(self.controllers):
            if isinstance(c, ControllerSpec):
                merged_params(self.smf, c.smf, f"controllers[{i}].smf")
                merged_params(self.ukf, c.ukf, f"controllers[{i}].ukf")
        return self
