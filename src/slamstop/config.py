"""The one configuration tree of a run, its YAML form, command-line overrides and presets.

A :class:`RunConfig` has five sections, each a frozen dataclass whose fields declare their
constraints (:mod:`slamstop.settings`):

* ``sim`` (:class:`SimConfig`): the world, the seed, the simulated time and the simulated
  robot, laser and odometry noise;
* ``slam`` (:class:`slamstop.slam.SlamConfig`): the graph-SLAM front end, back end and map;
* ``explore`` (:class:`slamstop.explore.ExploreConfig`): the explorer;
* ``stopping`` (:class:`StoppingConfig`): the criteria monitored, the one that ends a run,
  and how steps are cut on a log;
* ``bench`` (:class:`BenchConfig`): the worlds and seeds of an experiment.

Every run folder holds its ``config.yaml`` (:func:`dump_config`); :func:`load_config` reads
one back, so ``slamstop explore --config RUN/config.yaml`` repeats that run bit for bit.
:func:`apply_overrides` applies ``--set key.path=value`` overrides. Named presets are plain
entries of :data:`PRESETS` (``slamstop config dump --preset NAME``).
"""

from __future__ import annotations

import os
import re
import textwrap
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import yaml

from .errors import ConfigError, FormatError
from .explore.config import ExploreConfig
from .settings import (
    Check,
    NonNegative,
    NonNegativeInt,
    Positive,
    Range,
    Section,
    field_docs,
    unknown_key_message,
)
from .slam.config import SlamConfig

__all__ = [
    "RunConfig", "SimConfig", "StoppingConfig", "BenchConfig", "ExploreConfig", "SlamConfig",
    "PRESETS", "PAPER_CRITERIA", "STUDY_CRITERIA", "SHARED_MAPS", "get_preset", "paper_worlds", "load_config",
    "dump_config",
    "parse_config", "apply_overrides", "resolve_config", "yaml_load", "MAX_SIM_TIME", "MAX_SEEDS", "MAX_JOBS",
]


# ---------------------------------------------------------------------------- sections
def _spec_problem(spec: str) -> str | None:
    from .stopping import parse_criterion

    try:
        parse_criterion(spec)
    except ConfigError as exc:
        return f"is not a valid criterion ({exc})"
    return None


def _not_empty(text: str) -> str | None:
    return "must not be empty" if not text.strip() else None


def _not_empty_list(items: tuple[Any, ...]) -> str | None:
    return "must list at least one entry" if not items else None


CriterionSpec = Annotated[str, Check(_spec_problem)]
#: The most processes a sweep may start (``bench.jobs``).
MAX_JOBS = 1024
#: The longest simulated run (``sim.max_time``, s) and the most seeds per world of a sweep (``bench.seeds``)
MAX_SIM_TIME = 1e7
MAX_SEEDS = 100_000
WorldSpec = Annotated[str, Check(_not_empty)]


@dataclass(frozen=True)
class SimConfig(Section):
    """The simulated run: world, seed, duration, robot, laser and odometry noise.

    The defaults are the paper's robot: a 0.2 m disc at 0.2 m/s and 0.8 rad/s, with a 180°,
    1500-beam, 5 m laser scanning every 0.2 s, driven every 0.05 s.
    """

    _section: ClassVar[str] = "sim"

    #: a world preset (``slamstop worlds``), a generated world's spec such as
    #: ``office:size=40x30,seed=5`` or a map_server ``.yaml`` file (ignored by
    #: ``slamstop bench``, which takes ``bench.worlds``)
    world: WorldSpec = "bookstore"
    #: seeds the preset's layout (a generated world's start pose) and the one random generator
    #: of the simulation (odometry and range noise): the same seed gives the same run bit for
    #: bit (``bench``: seeds ``first_seed``.. ``first_seed`` + N - 1)
    seed: NonNegativeInt = 0
    #: simulated seconds to explore (a run may also end earlier by ``stopping``); at most
    #: 10^7 s (116 days: beyond any run that could finish)
    max_time: Annotated[float, Range(gt=0, le=MAX_SIM_TIME)] = 1200.0
    #: for a map_server map: close wall gaps up to this width (m)
    close_gaps: NonNegative = 0.5
    #: control period (s; at least 10^-4 s) and time between laser scans (s)
    dt: Annotated[float, Range(ge=1e-4)] = 0.05
    scan_period: Positive = 0.2
    #: laser: field of view (deg), beams (at most 10^5), range (m, at most 1000), range noise
    #: standard deviation (m)
    laser_fov_deg: Annotated[float, Range(gt=0, le=360)] = 180.0
    laser_beams: Annotated[int, Range(ge=2, le=100_000)] = 1500
    laser_max_range: Annotated[float, Range(gt=0, le=1000)] = 5.0
    laser_noise_std: NonNegative = 0.01
    #: robot: body radius (m, must equal ``explore.robot_radius``), speed limits (m/s, rad/s)
    robot_radius: Positive = 0.2
    robot_max_v: Positive = 0.2
    robot_max_w: Positive = 0.8
    #: odometry motion noise alpha1..alpha4 (Thrun et al., see ``slamstop.sim.OdometryNoise``)
    odometry_noise: tuple[NonNegative, NonNegative, NonNegative, NonNegative] = (0.05, 0.01, 0.01, 0.001)


@dataclass(frozen=True)
class StoppingConfig(Section):
    """When to stop: criteria as ``name:param=value,...`` specs (docs/stopping.md)."""

    _section: ClassVar[str] = "stopping"

    #: criteria monitored during a run (their triggers go to run.json and the bench table);
    #: ``slamstop replay`` replays them (default there: ``gamma``)
    criteria: tuple[CriterionSpec, ...] = ()
    #: the criterion that ends a run when it fires (monitored too); null: run to sim.max_time
    stop: CriterionSpec | None = None
    #: "stop or switch" (the paper's future work): when this criterion fires the explorer
    #: switches from exploration to active loop closing (revisits only) and the run goes on
    #: until ``stop`` (or sim.max_time); null: no switch
    switch: CriterionSpec | None = None
    #: end a run once every monitored criterion has fired (the paper's protocol in ``bench``)
    stop_when_done: bool = False
    #: logs (``slamstop slam``): a step record every this many metres travelled
    step_distance: Positive = 5.0

    def monitored(self) -> tuple[str, ...]:
        """The specs a run monitors: ``criteria`` plus ``switch`` and ``stop`` (once each)."""
        specs = tuple(c.strip() for c in self.criteria)
        for extra in (self.switch, self.stop):
            if extra is not None and extra.strip() not in specs:
                specs += (extra.strip(),)
        return specs


@dataclass(frozen=True)
class BenchConfig(Section):
    """An experiment (``slamstop bench``): every world with every seed, every criterion."""

    _section: ClassVar[str] = "bench"

    #: world presets or map_server ``.yaml`` files
    worlds: Annotated[tuple[WorldSpec, ...], Check(_not_empty_list)] = ("bookstore", "house")
    #: seeds per world (seeds first_seed..first_seed+seeds-1), at most 10^5
    seeds: Annotated[int, Range(ge=1, le=MAX_SEEDS)] = 5
    #: the first seed (e.g. 20 with ``seeds: 20`` for seeds 20-39: runs not seen when a
    #: threshold was chosen on seeds 0-19)
    first_seed: NonNegativeInt = 0
    #: parallel processes (``executor: ray`` without ``address``: the CPUs of the local Ray);
    #: at most 1024 (each is a process with its own interpreter and world: ~0.3-0.5 GB)
    jobs: Annotated[int, Range(ge=1, le=MAX_JOBS)] = 2
    #: who runs the explorations: ``local`` (``jobs`` processes on this machine) or ``ray``
    #: (one Ray task per run; ``pip install 'slamstop[ray]'``, docs/cluster.md); same results
    executor: Literal["local", "ray"] = "local"
    #: ``executor: ray``: the cluster (``HOST:PORT`` of its head, ``auto``, ``ray://HOST:10001``);
    #: null: start a local Ray with ``jobs`` CPUs
    address: str | None = None

    def validate(self) -> None:
        if self.address is not None and self.executor != "ray":
            raise ConfigError(f"bench.address ({self.address!r}) is for bench.executor=ray (give --executor ray)")
        if self.address is not None and not self.address.strip():
            raise ConfigError("bench.address must not be empty (null: a local Ray)")

    def execution_free(self) -> BenchConfig:
        """This section without how the runs are executed (``jobs``, ``executor``, ``address``
        at their defaults): what a run folder's ``config.yaml`` records of the sweep."""
        default = BenchConfig()
        return self.replace(jobs=default.jobs, executor=default.executor, address=default.address)


@dataclass(frozen=True)
class RunConfig(Section):
    """Everything a run is made from (see the module docstring)."""

    sim: SimConfig = field(default_factory=SimConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    explore: ExploreConfig = field(default_factory=ExploreConfig)
    stopping: StoppingConfig = field(default_factory=StoppingConfig)
    bench: BenchConfig = field(default_factory=BenchConfig)

    def validate(self) -> None:
        if self.explore.robot_radius != self.sim.robot_radius:
            raise ConfigError(f"explore.robot_radius ({self.explore.robot_radius}) must equal "
                              f"sim.robot_radius ({self.sim.robot_radius})")

    def with_values(self, values: Mapping[str, Any]) -> RunConfig:
        """A copy with ``{"section.key": value}`` changes (checked; unknown keys refused)."""
        data = self.to_dict()
        for path, value in values.items():
            _set_path(data, path, value)
        return RunConfig.from_dict(data)


# ---------------------------------------------------------------------------- presets
#: The paper's Table 2 criteria: temporal 10 min, coverage 90 % and 99 %, Γ < 2 % over 3 steps.
PAPER_CRITERIA: tuple[str, ...] = (
    "temporal:limit_s=600",
    "coverage:fraction=0.9",
    "coverage:fraction=0.99",
    "gamma:threshold=2,window=3",
)

#: where the paper's AWS maps are looked for: ``../shared/data/maps`` beside the checkout
SHARED_MAPS = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "maps"


def paper_worlds(maps_dir: Path | None = None) -> tuple[str, ...]:
    """The paper's two worlds: the AWS bookstore and small house maps when they are available
    (``../shared/data/maps`` beside the checkout, or ``maps_dir``), else the look-alike presets."""
    base = maps_dir or SHARED_MAPS
    aws = (base / "aws_bookstore" / "map.yaml", base / "aws_small_house" / "map.yaml")
    if all(p.exists() for p in aws):
        return tuple(str(p) for p in aws)
    return ("bookstore", "house")


def _paper() -> RunConfig:
    return RunConfig(sim=SimConfig(max_time=1800.0),
                     stopping=StoppingConfig(criteria=PAPER_CRITERIA, stop_when_done=True),
                     bench=BenchConfig(worlds=paper_worlds(), seeds=5))


def _paper_all() -> RunConfig:
    paper = _paper()
    return paper.replace(stopping=paper.stopping.replace(criteria=(*PAPER_CRITERIA, "frontiers")))


def _smoke() -> RunConfig:
    smoke = ("temporal:limit_s=60", "frontiers", "gamma:threshold=2,window=3")
    return RunConfig(sim=SimConfig(max_time=120.0), stopping=StoppingConfig(criteria=smoke, stop_when_done=True),
                     bench=BenchConfig(worlds=("room",), seeds=2))


#: The criteria of the stop-quality study (docs/study.md): the paper's, frontier exhaustion and
#: the Γ variants (window in time and in travel, smoothed).
STUDY_CRITERIA: tuple[str, ...] = (
    *PAPER_CRITERIA,
    "frontiers",
    "gamma_span:threshold=2,span=60,unit=time",
    "gamma_span:threshold=2,span=10,unit=distance",
    "gamma_smooth:threshold=2,alpha=0.5,window=2",
)


def _study() -> RunConfig:
    worlds = paper_worlds()
    if worlds != ("bookstore", "house"):
        worlds = (*worlds, "bookstore", "house")
    return RunConfig(sim=SimConfig(max_time=1800.0), stopping=StoppingConfig(criteria=STUDY_CRITERIA),
                     bench=BenchConfig(worlds=worlds, seeds=20))


def _logs() -> RunConfig:
    # real robot logs and bags (`slamstop slam`): drift is real and unknown, so the loop search
    # is sized by the graph's uncertainty and verified (docs/slam.md, "Adaptive loop search"),
    # the local map reaches back past a turn on the spot (fr079's junction), and the matcher
    # uses returns up to 40 m (a SICK's long corridors: their far walls hold the heading;
    # docs/slam.md, "Eleventh round"), and the odometry's rotation is fused where the data show
    # it the more precise (fr-clinic's; docs/slam.md, "Twelfth round"); the informative try
    # stays off: on the four logs it changed little, and mit-csail's east corridor lost
    # closures (docs/slam.md, "Informative closures")
    return RunConfig(slam=SlamConfig(loop_search="adaptive", local_map_nodes=20, match_max_range=40.0,
                                     odom_rotation_auto=True, loop_informative_ratio=0.0))


#: Named presets: name -> factory (factories, so map paths are looked up when asked for).
#: ``default`` is :class:`RunConfig` as it is.
PRESETS: dict[str, Callable[[], RunConfig]] = {
    "default": RunConfig,
    "paper": _paper,
    "paper-all": _paper_all,
    "smoke": _smoke,
    "study": _study,
    "logs": _logs,
}


def get_preset(name: str) -> RunConfig:
    """A named preset."""
    try:
        factory = PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r} (have: {', '.join(PRESETS)})") from None
    return factory()


# ---------------------------------------------------------------------------- YAML
class _Loader(yaml.SafeLoader):
    """YAML 1.1 safe loading, plus floats in exponent form without a dot (``1e-3``), which
    plain PyYAML reads as strings."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def yaml_load(text: str) -> Any:
    """Parse YAML text with the project's loader (raises ``yaml.YAMLError``)."""
    return yaml.load(text, Loader=_Loader)  # a SafeLoader subclass: no arbitrary objects


def parse_config(text: str, source: str = "<config>") -> RunConfig:
    """A RunConfig from YAML text; errors are prefixed with ``source``."""
    try:
        data = yaml_load(text)
    except RecursionError:
        raise FormatError("invalid YAML: nested too deeply", source) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise FormatError(f"invalid YAML: {problem}", source, line) from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise FormatError("a config file must be a YAML mapping of sections "
                          f"({', '.join(RunConfig.field_names())})", source)
    try:
        return RunConfig.from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_config(path: str | os.PathLike[str]) -> RunConfig:
    """Read a ``config.yaml`` (a run folder's, or one from ``slamstop config dump``)."""
    from .io.files import read_text_regular

    p = Path(path)
    if p.is_dir():
        p = p / "config.yaml"
    if not p.exists():
        raise FormatError("no such config file", p)
    return parse_config(read_text_regular(p), str(p))


def dump_config(config: RunConfig | str = "default") -> str:
    """A complete, loadable YAML file of ``config`` (or of the preset of that name), every key
    with the comment its field has in the source."""
    cfg = get_preset(config) if isinstance(config, str) else config
    out = ["# slamstop run configuration: `slamstop explore --config FILE` (or slam, bench, replay);",
           "# change single keys with --set section.key=value. Every key is listed."]
    for name in RunConfig.field_names():
        section = getattr(cfg, name)
        out += ["", f"{name}:"]
        docs = field_docs(type(section))
        for key, value in section.to_dict().items():
            if key in docs:
                out += [f"  # {line}" for line in textwrap.wrap(docs[key], 94)]
            text = yaml.safe_dump({key: value}, default_flow_style=True, width=10**6).strip()
            out.append(f"  {text[1:-1]}")  # {key: value} -> key: value
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------- overrides
def _set_path(data: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    if len(keys) != 2 or not all(keys):
        raise ConfigError(f"bad key {path!r}: give section.key (sections: {', '.join(RunConfig.field_names())})")
    section, key = keys
    if section not in data:
        raise ConfigError(unknown_key_message(section, section, RunConfig.field_names()))
    if key not in data[section]:
        raise ConfigError(unknown_key_message(path, key, tuple(data[section])))
    data[section][key] = value


def parse_override(text: str) -> tuple[str, Any]:
    """``"slam.loop_min_score=0.6"`` -> ``("slam.loop_min_score", 0.6)`` (the value is YAML:
    numbers, ``true``/``false``, ``null``, ``[a, b]`` lists, else a string)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"bad --set {text!r}: give KEY=VALUE, e.g. slam.loop_min_score=0.6")
    try:
        value = yaml_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        value = raw  # not YAML: take the text as it is (the field's type check decides)
    return key.strip(), value


def apply_overrides(config: RunConfig, overrides: Sequence[str]) -> RunConfig:
    """``config`` with ``--set`` overrides applied in order (each checked)."""
    if not overrides:
        return config
    return config.with_values(dict(parse_override(o) for o in overrides))


def resolve_config(*, config_file: str | None = None, preset: str | None = None,
                   flags: Mapping[str, Any] | None = None, overrides: Sequence[str] = ()) -> RunConfig:
    """The configuration of a command: a file or a preset (else the defaults), then the
    command's own flags (``{"sim.world": ..., ...}``, ``None`` values skipped), then ``--set``."""
    if config_file is not None and preset is not None:
        raise ConfigError("give --config FILE or --preset NAME, not both")
    base = load_config(config_file) if config_file is not None else get_preset("default" if preset is None else preset)
    given = {k: v for k, v in (flags or {}).items() if v is not None}
    if given:
        base = base.with_values(given)
    return apply_overrides(base, overrides)
