"""The run directory: creating or reopening one, and refusing a changed config on resume.

``open_run_dir`` writes ``config.toml`` into a new (or empty) folder, or reads it back on
``--resume``, which may change only ``RESUMABLE_CHANGES``; ``check_unchanged`` compares a
checkpoint's saved config with the run's. ``check_out_dir`` guards an evaluation's or an
analysis's ``--out DIR``.
"""

from __future__ import annotations

import os

from jaxlc.config import Config, dump_toml, load_config, to_dict
from jaxlc.errors import RunError
from jaxlc.harness import hosts

CONFIG_FILE = "config.toml"


def open_run_dir(cfg: Config | None, run_dir: str, resume: bool) -> Config:
    """Create (or, with resume, reopen) a run directory; returns the config it runs."""
    path = os.path.join(run_dir, CONFIG_FILE)
    if resume:
        if not os.path.exists(path):
            raise RunError(f"--resume {run_dir}: no {CONFIG_FILE} there, so it is not a jaxlc run directory")
        saved = load_config(path, saved=True)
        if cfg is None or cfg == saved:
            return saved
        changed = config_changes(cfg, to_dict(saved))
        refused = [k for k in changed if not k.startswith(RESUMABLE_CHANGES)]
        if refused:
            raise RunError(
                f"--resume {run_dir}: a resumed run keeps its config; {', '.join(refused)} would change "
                f"what it trains (only {', '.join(RESUMABLE_CHANGES)}* may change): train a new run"
            )
        dump_toml(cfg, path)
        hosts.say(f"resuming with {', '.join(changed)} changed")
        return cfg
    if cfg is None:
        raise ValueError("a config is needed for a new run")
    if os.path.exists(path):
        raise RunError(f"{run_dir} already holds a run; pass --resume {run_dir} to continue it, or another --out")
    if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        raise RunError(f"--out {run_dir} is a file; name a new or empty folder for the run")
    if os.path.isdir(run_dir) and os.listdir(run_dir):  # never write over files that are not a run's
        raise RunError(
            f"--out {run_dir} holds files but no jaxlc run ({', '.join(sorted(os.listdir(run_dir))[:3])}"
            f"{', ...' if len(os.listdir(run_dir)) > 3 else ''}); name a new or empty folder"
        )
    try:
        os.makedirs(run_dir, exist_ok=True)
    except OSError as err:
        raise RunError(f"--out {run_dir}: cannot create the folder ({err.strerror}: {err.filename})") from None
    dump_toml(cfg, path)
    return cfg


# Keys a resumed run may change from the config its checkpoints were written with.
RESUMABLE_CHANGES = ("train.checkpoint_every", "train.keep_checkpoints", "eval.")


def config_changes(cfg: Config, saved: dict) -> list[str]:
    """The ``section.key`` names where ``cfg`` differs from ``saved`` (a ``to_dict``, as saved in JSON)."""
    now = to_dict(cfg)
    changed = [
        f"{name}.{key}"
        for name, table in now.items()
        for key, value in table.items()
        if saved.get(name, {}).get(key) != value
    ]
    return changed + [f"{name}.{key}" for name, table in saved.items() for key in table if key not in now.get(name, {})]


def check_unchanged(cfg: Config, saved: dict, run_dir: str) -> None:
    """Refuse to resume when the run's config differs from the one its checkpoint was
    written with (beyond ``RESUMABLE_CHANGES``): the result would be neither run."""
    refused = [k for k in config_changes(cfg, saved) if not k.startswith(RESUMABLE_CHANGES)]
    if refused:
        raise RunError(
            f"--resume {run_dir}: its {CONFIG_FILE} differs from the config its checkpoints were written "
            f"with in {', '.join(refused)}; restore those values, or train a new run"
        )


def open_run_dir_everywhere(cfg: Config | None, run_dir: str, resume: bool) -> Config:
    """open_run_dir on process 0; the other processes stop with it if it refuses, and
    otherwise read the config it wrote (a single process: just open_run_dir)."""
    if hosts.count() == 1:
        return open_run_dir(cfg, run_dir, resume)
    error = None
    if hosts.is_primary():
        try:
            cfg = open_run_dir(cfg, run_dir, resume)
        except RunError as err:
            error = err
    if not hosts.agree(error is None):
        raise error or RunError(f"process 0 could not open the run directory {run_dir} (see its output)")
    return cfg if hosts.is_primary() else load_config(os.path.join(run_dir, CONFIG_FILE), saved=True)


def check_out_dir(out_dir: str | None) -> None:
    """An analysis's ``--out DIR`` must be a new or empty directory: it never overwrites an earlier result."""
    if out_dir is not None and os.path.exists(out_dir) and not (os.path.isdir(out_dir) and not os.listdir(out_dir)):
        raise RunError(f"--out {out_dir} exists and is not an empty directory; name a new or empty one")
