"""Where the command line caches compiled programs (jaxlc.compile_cache)."""

import os

import jax
import pytest

from jaxlc import compile_cache


@pytest.fixture
def clean_env(monkeypatch):
    for name in ("JAX_COMPILATION_CACHE_DIR", "JAX_COMPILATION_CACHE_MAX_SIZE", compile_cache.ENV, "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def test_the_cache_defaults_to_the_users_cache_directory(clean_env, tmp_path):
    clean_env.setenv("HOME", str(tmp_path))
    assert compile_cache.cache_dir() == os.path.join(str(tmp_path), ".cache", "jaxlc", "xla")
    clean_env.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache.cache_dir() == os.path.join(str(tmp_path / "xdg"), "jaxlc", "xla")


@pytest.mark.parametrize("value", ["off", "OFF", "0", "no"])
def test_the_cache_can_be_turned_off(clean_env, value):
    clean_env.setenv(compile_cache.ENV, value)
    assert compile_cache.cache_dir() is None and compile_cache.enable() is None
    assert "JAX_COMPILATION_CACHE_DIR" not in os.environ


def test_jaxs_own_setting_is_left_alone_and_an_imported_jax_is_updated(clean_env, tmp_path):
    clean_env.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax's"))
    assert compile_cache.enable() == str(tmp_path / "jax's")
    assert "JAX_COMPILATION_CACHE_MAX_SIZE" not in os.environ  # no bound added to JAX's own cache
    clean_env.delenv("JAX_COMPILATION_CACHE_DIR")
    clean_env.setenv(compile_cache.ENV, str(tmp_path / "ours"))
    before = jax.config.jax_compilation_cache_dir
    try:
        assert compile_cache.enable() == str(tmp_path / "ours")
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "ours")  # jax was imported already
        assert jax.config.jax_compilation_cache_max_size == compile_cache.MAX_BYTES
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
        jax.config.update("jax_compilation_cache_max_size", -1)
