"""Entity types and their attribute distributions (docs/design.md §3.1).

Entities of a scene are laid out in fixed *type slots*: all adult slots first, then bicycles, children,
obstacles, and finally the discs of wall chains (type OBSTACLE). A slot whose entity is absent in a given
episode (counts may be ranges) is padded and has ``present = False``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum


class EntityType(IntEnum):
    """Type ids, used for the one-hot feature and for per-type metrics."""

    ADULT = 0
    BICYCLE = 1
    CHILD = 2
    OBSTACLE = 3


NUM_ENTITY_TYPES = len(EntityType)
MOVING_TYPES = (EntityType.ADULT, EntityType.BICYCLE, EntityType.CHILD)
TYPE_NAMES = tuple(t.name.lower() for t in EntityType)  # ("adult", "bicycle", "child", "obstacle")


@dataclass
class EntityTypeConfig:
    """Distribution of one entity type.

    count: ``[min, max]`` entities per episode (inclusive, drawn uniformly per episode).
    radius: ``[low, high]`` metres, uniform. v_pref: ``[low, high]`` m/s, uniform (0 for obstacles).
    """

    count: list[int] = field(default_factory=lambda: [8, 8])
    radius: list[float] = field(default_factory=lambda: [0.2, 0.4])
    v_pref: list[float] = field(default_factory=lambda: [0.4, 0.8])


@dataclass
class EntitiesConfig:
    """Per-type distributions; defaults are the paper's scene (8 A, 8 B, 8 C, 3 O)."""

    adult: EntityTypeConfig = field(default_factory=lambda: EntityTypeConfig([8, 8], [0.2, 0.4], [0.4, 0.8]))
    bicycle: EntityTypeConfig = field(
        default_factory=lambda: EntityTypeConfig([8, 8], [0.3, 0.6], [0.5, 1.5])
    )
    child: EntityTypeConfig = field(default_factory=lambda: EntityTypeConfig([8, 8], [0.1, 0.4], [0.3, 1.0]))
    obstacle: EntityTypeConfig = field(
        default_factory=lambda: EntityTypeConfig([3, 3], [0.3, 0.7], [0.0, 0.0])
    )

    def by_type(self) -> dict[EntityType, EntityTypeConfig]:
        """The four type configs keyed by ``EntityType``, in slot order."""
        return {t: getattr(self, name) for t, name in zip(EntityType, TYPE_NAMES, strict=True)}


@dataclass
class RobotConfig:
    """The robot: a holonomic disc. ``start``/``goal`` in metres; ``random_start_goal`` draws both per
    episode on opposite sides of the scene instead."""

    radius: float = 0.3
    v_pref: float = 0.6
    start: list[float] = field(default_factory=lambda: [0.0, -5.0])
    goal: list[float] = field(default_factory=lambda: [0.0, 5.0])
    random_start_goal: bool = False


def validate_entities(cfg: EntitiesConfig, prefix: str = "entities") -> None:
    """Raise ``ValueError`` naming the key (e.g. ``entities.child.count``) for impossible settings."""
    for name in TYPE_NAMES:
        tc = getattr(cfg, name)
        key = f"{prefix}.{name}"
        for attr in ("count", "radius", "v_pref"):
            value = list(getattr(tc, attr))
            if len(value) != 2:
                raise ValueError(f"{key}.{attr} must be [min, max], got {value}")
            lo, hi = value
            if lo > hi:
                raise ValueError(f"{key}.{attr}: min {lo} > max {hi}")
            if lo < 0:
                raise ValueError(f"{key}.{attr} must be non-negative, got {value}")
        if tc.radius[0] <= 0:
            raise ValueError(f"{key}.radius must be positive, got {list(tc.radius)}")
        if name == "obstacle" and tc.v_pref[1] != 0:
            raise ValueError(f"{key}.v_pref must be [0, 0] (obstacles never move), got {list(tc.v_pref)}")
