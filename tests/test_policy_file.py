"""Exported policy files: written by the project's writer, read back, refused when of another format."""

import jax
import pytest
from flax import serialization

from jaxlc.agent import d3qn
from jaxlc.cli import main as jaxlc
from jaxlc.config import load_config
from jaxlc.harness.policy_file import FORMAT_VERSION, PolicyFileError, load_policy, save_policy


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    """A tiny network's policy file, as ``jaxlc train`` writes one."""
    cfg = load_config("smoke")
    agent = cfg.agent_config(conv_features=(2,), hidden=(4,))
    params = d3qn.init(jax.random.PRNGKey(0), agent, cfg.make_env().observation_shape).params
    path = tmp_path_factory.mktemp("policies") / "d3qn_seed0.msgpack"
    save_policy(str(path), params, agent, "d3qn", 0, cfg)
    return path


def test_a_policy_file_reads_back(policy):
    loaded = load_policy(policy)
    assert (loaded.method, loaded.seed, loaded.agent.hidden) == ("d3qn", 0, (4,))


@pytest.mark.parametrize("version", [FORMAT_VERSION - 1, None])
def test_a_policy_file_of_another_format_is_refused_in_one_line_and_left_alone(policy, tmp_path, capsys, version):
    payload = serialization.msgpack_restore(policy.read_bytes())
    payload = {k: v for k, v in payload.items() if k != "format_version"}
    path = tmp_path / "old.msgpack"
    path.write_bytes(
        serialization.msgpack_serialize(payload | ({} if version is None else {"format_version": version}))
    )
    before = path.read_bytes()
    words = [
        str(path),
        f"policy file format {'none' if version is None else version}",
        f"reads format {FORMAT_VERSION}",
    ]
    with pytest.raises(PolicyFileError) as err:
        load_policy(path)
    assert "\n" not in str(err.value) and all(w in str(err.value) for w in words), str(err.value)
    for argv in (["evaluate", "--policy", str(path)], ["viz", "--policy", str(path), "--out", str(tmp_path)]):
        assert jaxlc(argv) == 2
        out = capsys.readouterr().err
        assert len(out.strip().splitlines()) == 1 and all(w in out for w in words), out
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["old.msgpack"]
