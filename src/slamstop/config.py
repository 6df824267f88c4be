"""Typed configurations and the named experiment presets.

Each section of a run has its own frozen dataclass next to the code it configures
(:class:`slamstop.explore.ExploreConfig`, :class:`slamstop.slam.SlamConfig`); this module
holds the experiment-level one, :class:`BenchConfig`, and the named presets (plain entries of
:data:`PRESETS`, as in nerfstudio). ``slamstop config dump [--preset NAME]`` prints one as YAML.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from .errors import ConfigError

__all__ = ["BenchConfig", "PRESETS", "PAPER_CRITERIA", "get_preset", "paper_worlds", "dump_config"]

#: The paper's Table 2 criteria: temporal 10 min, coverage 90 % and 99 %, Γ < 2 % over 3 steps.
PAPER_CRITERIA: tuple[str, ...] = (
    "temporal:limit_s=600",
    "coverage:fraction=0.9",
    "coverage:fraction=0.99",
    "gamma:threshold=2,window=3",
)

_SHARED_MAPS = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "maps"  # beside the checkout


def paper_worlds(maps_dir: Path | None = None) -> tuple[str, ...]:
    """The paper's two worlds: the AWS bookstore and small house maps when they are available
    (``../shared/data/maps`` beside the checkout, or ``maps_dir``), else the look-alike presets."""
    base = maps_dir or _SHARED_MAPS
    aws = (base / "aws_bookstore" / "map.yaml", base / "aws_small_house" / "map.yaml")
    if all(p.exists() for p in aws):
        return tuple(str(p) for p in aws)
    return ("bookstore", "house")


@dataclass(frozen=True)
class BenchConfig:
    """One experiment: explorations of every world with every seed, all criteria monitored.

    Attributes:
        worlds: preset names (``slamstop worlds``) or map_server YAML paths.
        seeds: number of seeds per world (seeds 0..seeds-1).
        criteria: criterion specs monitored during each run (``name:param=value,...``).
        max_time: hard limit of simulated time per run (s); a run also ends once every
            criterion has fired (the paper's protocol: all criteria are checked in one run).
        jobs: parallel processes.
        utility: the explorer's candidate ranking (``slamstop.explore`` utility modes).
    """

    worlds: tuple[str, ...] = ("bookstore", "house")
    seeds: int = 5
    criteria: tuple[str, ...] = PAPER_CRITERIA
    max_time: float = 1800.0
    jobs: int = 2
    utility: str | None = None

    def __post_init__(self) -> None:
        if not self.worlds:
            raise ConfigError("bench: give at least one world")
        if self.seeds < 1:
            raise ConfigError(f"bench: seeds must be >= 1, got {self.seeds}")
        if not self.criteria:
            raise ConfigError("bench: give at least one criterion")
        if not self.max_time > 0:
            raise ConfigError(f"bench: max_time must be > 0, got {self.max_time}")
        if self.jobs < 1:
            raise ConfigError(f"bench: jobs must be >= 1, got {self.jobs}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["worlds"], d["criteria"] = list(self.worlds), list(self.criteria)
        return d

    def with_(self, **changes: Any) -> BenchConfig:
        """A copy with some fields changed (None values are ignored)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


def _paper() -> BenchConfig:
    return BenchConfig(worlds=paper_worlds(), seeds=5, criteria=PAPER_CRITERIA, max_time=1800.0)


def _paper_all() -> BenchConfig:
    extra = ("frontiers",)
    return replace(_paper(), criteria=PAPER_CRITERIA + extra)


def _smoke() -> BenchConfig:
    return BenchConfig(worlds=("room",), seeds=2, criteria=("temporal:limit_s=60", "frontiers",
                       "gamma:threshold=2,window=3"), max_time=120.0)


#: Named presets: name -> factory (factories, so paths are looked up when asked for).
PRESETS: dict[str, Any] = {
    "paper": _paper,
    "paper-all": _paper_all,
    "smoke": _smoke,
}


def get_preset(name: str) -> BenchConfig:
    """A named experiment preset."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ConfigError(f"unknown preset {name!r} (have: {', '.join(PRESETS)})") from None


def dump_config(name: str) -> str:
    """The preset ``name`` as YAML, together with the explorer's and SLAM's default sections."""
    import yaml

    from .explore import ExploreConfig
    from .slam import SlamConfig

    doc = {"bench": get_preset(name).to_dict(), "explore": ExploreConfig().to_dict(),
           "slam": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(SlamConfig()).items()}}
    return yaml.safe_dump(doc, sort_keys=False)
