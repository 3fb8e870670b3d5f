"""The demonstration file format (one for human and expert demos), version ``FORMAT_VERSION``.

A demo file is an ``.npz`` archive holding E episodes, N = sum(lengths) transitions and
F = N + E frames:

=====================  ==========  ============  ==========================================
array                  dtype       shape         meaning
=====================  ==========  ============  ==========================================
``frames``             uint8       (F, H, W)     BEV frames, each stored once: episode e
                                                 contributes lengths[e] + 1 frames, its
                                                 first frame then the one after each step
``actions``            int32       (N,)          decision taken at each transition
``rewards``            float32     (N,)
``terminated``         bool        (N,)
``truncated``          bool        (N,)
``episode_ids``        int32       (N,)          0..E-1, transitions of an episode are
                                                 contiguous and in order
``lengths``            int32       (E,)          transitions per episode
``success``            bool        (E,)          episode outcome
``collision``          bool        (E,)          (kept, marked, filterable)
``metadata``           str         ()            JSON: format_version, jaxlc_version,
                                                 source ("human", "expert" or "mixed"), created
                                                 (ISO 8601 UTC), env_config, env_params,
                                                 frame_stack, notes
=====================  ==========  ============  ==========================================

The observation of transition t of episode e is the frame stack ending at its frame t,
oldest first, with the episode's first frame repeated before it started (exactly what
the environment returns); the next observation ends at frame t + 1. ``observations``
rebuilds them. Writes are atomic: a temporary file in the target folder, then a rename.
A file of another format version is refused in one line; the metadata records every
EnvConfig and EnvParams field, and a file must hold them all to load for a scenario.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
from datetime import datetime, timezone

import jax
import numpy as np

from jaxlc import __version__
from jaxlc.errors import other_format
from jaxlc.files import atomic_write
from jaxlc.sim.params import EnvConfig, EnvParams

# The layout of a demo file: its arrays and metadata keys, and the EnvConfig and EnvParams
# fields its metadata records. A field added, removed or meaning something else is a new version.
FORMAT_VERSION = 2
SOURCES = ("human", "expert", "mixed")  # "mixed": merged from both
_ARRAYS = {
    "frames": (np.uint8, 3),
    "actions": (np.int32, 1),
    "rewards": (np.float32, 1),
    "terminated": (np.bool_, 1),
    "truncated": (np.bool_, 1),
    "episode_ids": (np.int32, 1),
    "lengths": (np.int32, 1),
    "success": (np.bool_, 1),
    "collision": (np.bool_, 1),
}
# EnvConfig fields that change what a demonstration means (not just how it is drawn).
_SCENARIO_FIELDS = tuple(f.name for f in dataclasses.fields(EnvConfig) if not f.name.startswith("render_"))


class DemoFormatError(ValueError):
    """A demo file is missing something, malformed, or recorded for another scenario."""


@dataclasses.dataclass(frozen=True)
class Episode:
    """One recorded episode, host side: the unit demo sets are built from."""

    frames: np.ndarray  # (L + 1, H, W) uint8: the first frame, then the one after each step
    actions: np.ndarray  # (L,) int
    rewards: np.ndarray  # (L,) float
    terminated: np.ndarray  # (L,) bool
    truncated: np.ndarray  # (L,) bool
    success: bool
    collision: bool


@dataclasses.dataclass(frozen=True)
class DemoSet:
    frames: np.ndarray  # (F, H, W) uint8
    actions: np.ndarray  # (N,) int32
    rewards: np.ndarray  # (N,) float32
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool
    episode_ids: np.ndarray  # (N,) int32
    lengths: np.ndarray  # (E,) int32
    success: np.ndarray  # (E,) bool
    collision: np.ndarray  # (E,) bool
    metadata: dict

    @property
    def num_episodes(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def num_transitions(self) -> int:
        return int(self.actions.shape[0])

    @property
    def frame_offsets(self) -> np.ndarray:  # (E,) index of each episode's first frame
        return np.concatenate([[0], np.cumsum(self.lengths + 1)[:-1]]).astype(np.int64)

    @property
    def step_in_episode(self) -> np.ndarray:  # (N,) t of each transition
        starts = np.concatenate([[0], np.cumsum(self.lengths)[:-1]])
        return (np.arange(self.num_transitions) - np.repeat(starts, self.lengths)).astype(np.int64)

    def frame_index(self, next_obs: bool = False) -> np.ndarray:
        """(N, K) indices into ``frames`` of each transition's (next) observation stack."""
        k = int(self.metadata["frame_stack"])
        t = self.step_in_episode + (1 if next_obs else 0)
        lag = np.arange(k) - (k - 1)  # -3, -2, -1, 0 for K = 4
        within = np.maximum(t[:, None] + lag[None, :], 0)  # repeat the first frame
        return self.frame_offsets[self.episode_ids][:, None] + within

    def observations(self, next_obs: bool = False) -> np.ndarray:
        """(N, H, W, K) uint8 observation stacks, oldest frame first."""
        return np.moveaxis(self.frames[self.frame_index(next_obs)], 1, -1)

    def select_episodes(self, keep: np.ndarray) -> DemoSet:
        """The episodes where ``keep`` (E,) is true, renumbered."""
        keep = np.asarray(keep, bool)
        frame_keep = np.repeat(keep, self.lengths + 1)
        trans_keep = np.repeat(keep, self.lengths)
        new_ids = np.cumsum(keep) - 1
        return dataclasses.replace(
            self,
            frames=self.frames[frame_keep],
            actions=self.actions[trans_keep],
            rewards=self.rewards[trans_keep],
            terminated=self.terminated[trans_keep],
            truncated=self.truncated[trans_keep],
            episode_ids=new_ids[self.episode_ids[trans_keep]].astype(np.int32),
            lengths=self.lengths[keep],
            success=self.success[keep],
            collision=self.collision[keep],
        )

    def without_collisions(self) -> DemoSet:
        """Only the safe episodes (the paper treats human decisions as safe)."""
        return self.select_episodes(~self.collision)

    @classmethod
    def from_episodes(cls, episodes: list[Episode], metadata: dict) -> DemoSet:
        """Concatenate episodes in order (validated)."""
        if not episodes:
            raise ValueError("from_episodes needs at least one episode")
        lengths = np.asarray([len(e.actions) for e in episodes], np.int32)
        cat = lambda name, dtype: np.concatenate([np.asarray(getattr(e, name), dtype) for e in episodes])
        demos = cls(
            frames=cat("frames", np.uint8),
            actions=cat("actions", np.int32),
            rewards=cat("rewards", np.float32),
            terminated=cat("terminated", np.bool_),
            truncated=cat("truncated", np.bool_),
            episode_ids=np.repeat(np.arange(len(episodes), dtype=np.int32), lengths),
            lengths=lengths,
            success=np.asarray([e.success for e in episodes], np.bool_),
            collision=np.asarray([e.collision for e in episodes], np.bool_),
            metadata=metadata,
        )
        validate(demos, "episodes")
        return demos


def _params_dict(params: EnvParams) -> dict:
    flat = jax.tree_util.tree_flatten_with_path(params)[0]
    return {jax.tree_util.keystr(path): np.asarray(leaf).tolist() for path, leaf in flat}


def make_metadata(config: EnvConfig, params: EnvParams, source: str, notes: str = "") -> dict:
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    return {
        "format_version": FORMAT_VERSION,
        "jaxlc_version": __version__,
        "source": source,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "env_config": dataclasses.asdict(config),
        "env_params": _params_dict(params),
        "frame_stack": config.frame_stack,
        "notes": notes,
    }


def save(demos: DemoSet, path: str | os.PathLike) -> None:
    """Write atomically (a temporary file in the same folder, then a rename)."""
    validate(demos, str(path))
    arrays = {name: getattr(demos, name) for name in _ARRAYS}
    arrays["metadata"] = np.asarray(json.dumps(demos.metadata))
    atomic_write(path, lambda f: np.savez_compressed(f, **arrays), binary=True)


def load(path: str | os.PathLike, config: EnvConfig | None = None, params: EnvParams | None = None) -> DemoSet:
    """Read and validate a demo file; with ``config`` / ``params``, also check that it was
    recorded for that scenario. Raises DemoFormatError naming the field at fault."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise DemoFormatError(f"{path}: no such demo file")
    if os.path.isdir(path):
        raise DemoFormatError(f"{path}: a folder, not a demo file (a .npz that jaxlc demos generate or record wrote)")
    with open(path, "rb") as f:
        raw = f.read()
    if not raw.startswith(b"PK"):  # an .npz is a zip archive
        raise DemoFormatError(f"{path}: not a demo file (a demo file is an .npz archive; this is not one)")
    try:
        archive = np.load(io.BytesIO(raw), allow_pickle=False)
        contents = {name: archive[name] for name in archive.files}
    except Exception as e:  # zipfile.BadZipFile, EOFError, ValueError on truncation
        raise DemoFormatError(f"{path}: not a readable demo file (truncated or corrupt?): {e}") from e
    if "metadata" not in contents:
        raise DemoFormatError(f"{path}: missing array 'metadata'")
    try:
        metadata = json.loads(str(contents.pop("metadata")))
    except json.JSONDecodeError as e:
        raise DemoFormatError(f"{path}: 'metadata' is not valid JSON: {e}") from e
    version = metadata.get("format_version") if isinstance(metadata, dict) else None
    if version != FORMAT_VERSION:
        fix = "regenerate it (jaxlc demos generate, or record it again), or use the jaxlc that wrote it"
        writer = metadata.get("jaxlc_version") if isinstance(metadata, dict) else None
        raise DemoFormatError(other_format(path, "demo file", version, FORMAT_VERSION, __version__, fix, writer))
    for name, (dtype, ndim) in _ARRAYS.items():
        if name not in contents:
            raise DemoFormatError(f"{path}: missing array {name!r}")
        arr = contents[name]
        if arr.dtype != dtype or arr.ndim != ndim:
            raise DemoFormatError(
                f"{path}: array {name!r} must be {np.dtype(dtype).name} with {ndim} dimension(s), "
                f"got {arr.dtype.name} with shape {arr.shape}"
            )
    demos = DemoSet(**{name: contents[name] for name in _ARRAYS}, metadata=metadata)
    validate(demos, path)
    if config is not None:
        check_scenario(demos, config, params, path)
    return demos


def validate(demos: DemoSet, where: str = "demos") -> None:
    """Consistency of sizes, ids, actions and metadata; raises DemoFormatError."""

    def fail(msg: str):
        raise DemoFormatError(f"{where}: {msg}")

    for key in ("format_version", "source", "frame_stack", "env_config"):
        if key not in demos.metadata:
            fail(f"metadata is missing {key!r}")
    if demos.metadata["source"] not in SOURCES:
        fail(f"metadata.source must be one of {SOURCES}, got {demos.metadata['source']!r}")
    n, e = demos.num_transitions, demos.num_episodes
    for name in ("rewards", "terminated", "truncated", "episode_ids"):
        if getattr(demos, name).shape != (n,):
            fail(f"array {name!r} must have shape ({n},) like 'actions', got {getattr(demos, name).shape}")
    for name in ("success", "collision"):
        if getattr(demos, name).shape != (e,):
            fail(f"array {name!r} must have shape ({e},) like 'lengths', got {getattr(demos, name).shape}")
    if np.any(demos.lengths < 1) or int(demos.lengths.sum()) != n:
        fail(f"'lengths' must be positive and sum to the {n} transitions, got sum {int(demos.lengths.sum())}")
    if demos.frames.shape[0] != n + e:
        fail(f"array 'frames' must hold transitions + episodes = {n + e} frames, got {demos.frames.shape[0]}")
    cfg = demos.metadata["env_config"]
    expected_hw = (cfg.get("obs_height"), cfg.get("obs_width"))
    if demos.frames.shape[1:] != expected_hw:
        fail(
            f"array 'frames' must be (F, {expected_hw[0]}, {expected_hw[1]}) per metadata.env_config, got {demos.frames.shape}"
        )
    if not np.array_equal(demos.episode_ids, np.repeat(np.arange(e, dtype=np.int32), demos.lengths)):
        fail("'episode_ids' must number the episodes 0..E-1, contiguous and in order, matching 'lengths'")
    if n and (demos.actions.min() < 0 or demos.actions.max() > 4):
        fail(f"'actions' must be in [0, 4], got range [{demos.actions.min()}, {demos.actions.max()}]")
    bad = np.flatnonzero(~np.isfinite(demos.rewards))
    if bad.size:
        fail(f"'rewards' must be finite, got {demos.rewards[bad[0]]} at transition {bad[0]} ({bad.size} in all)")
    ends = np.cumsum(demos.lengths) - 1
    done = demos.terminated | demos.truncated
    if not np.all(done[ends]) or int(done.sum()) != e:
        fail("each episode must end with its only terminated or truncated transition")


def check_scenario(demos: DemoSet, config: EnvConfig, params: EnvParams | None = None, where: str = "demos") -> None:
    """The demos were recorded for this scenario: same static config, same parameters."""
    recorded = demos.metadata["env_config"]
    current = dataclasses.asdict(config)
    for name in _SCENARIO_FIELDS:
        if recorded.get(name) != current[name]:
            raise DemoFormatError(
                f"{where}: recorded with env_config.{name} = {recorded.get(name)!r}, but the training "
                f"config has {current[name]!r}"
            )
    if params is not None and "env_params" in demos.metadata:
        recorded_params = demos.metadata["env_params"]
        for name, value in _params_dict(params).items():
            if name not in recorded_params:
                raise DemoFormatError(f"{where}: its metadata does not record env_params{name}")
            recorded_value = recorded_params[name]
            if not np.allclose(np.asarray(recorded_value, float), np.asarray(value, float), rtol=1e-6, equal_nan=True):
                raise DemoFormatError(
                    f"{where}: recorded with env_params{name} = {recorded_value}, but the training config has {value}"
                )


def merge(sets: list[DemoSet]) -> DemoSet:
    """Concatenate several demo sets of one scenario (sources may differ)."""
    if not sets:
        raise ValueError("merge needs at least one demo set")
    first = sets[0]
    mine = first.metadata["env_config"]
    for i, other in enumerate(sets[1:], start=1):
        theirs = other.metadata["env_config"]
        if theirs != mine:
            diff = [k for k in mine if mine[k] != theirs.get(k)]
            raise DemoFormatError(f"demo set {i} was recorded for another scenario (env_config differs in {diff})")
    cat = lambda name: np.concatenate([getattr(s, name) for s in sets])
    offsets = np.cumsum([0] + [s.num_episodes for s in sets[:-1]])
    sources = sorted({s.metadata["source"] for s in sets})
    source = sources[0] if len(sources) == 1 else "mixed"
    metadata = dict(first.metadata, source=source, notes=f"merged from {len(sets)} sets")
    merged = DemoSet(
        frames=cat("frames"),
        actions=cat("actions"),
        rewards=cat("rewards"),
        terminated=cat("terminated"),
        truncated=cat("truncated"),
        episode_ids=np.concatenate([s.episode_ids + o for s, o in zip(sets, offsets)]).astype(np.int32),
        lengths=cat("lengths"),
        success=cat("success"),
        collision=cat("collision"),
        metadata=metadata,
    )
    validate(merged, "merged demos")
    return merged
