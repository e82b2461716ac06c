from dataclasses import dataclass, field
from typing import Literal

import pytest

from pipeline.config import (
    ConfigError,
    apply_overrides,
    build_config,
    load_params,
    params_hash,
)


@dataclass(frozen=True)
class Inner:
    threshold: float = field(default=0.05, metadata={"range": (0.01, 1.0)})


@dataclass(frozen=True)
class Cfg:
    count: int = field(default=3, metadata={"range": (1, 10)})
    name: str = "a"
    kind: Literal["push", "grasp"] = "push"
    modes: tuple[str, ...] = field(default=("x",), metadata={"choices": ("x", "y")})
    flag: bool = False
    inner: Inner = Inner()


def test_defaults_and_values():
    cfg = build_config(Cfg, {"count": 5, "inner": {"threshold": 0.1}, "modes": ["x", "y"]}, "s")
    assert cfg == Cfg(count=5, inner=Inner(0.1), modes=("x", "y"))
    assert build_config(Cfg, None, "s") == Cfg()


@pytest.mark.parametrize(
    "raw, message",
    [
        ({"cuont": 1}, "unknown key 's.cuont'; valid keys in 's': count, flag, inner, kind"),
        ({"count": "three"}, "s.count: expected an integer, got 'three'"),
        ({"count": 11}, "s.count: 11 is out of range; valid range: [1, 10]"),
        ({"count": True}, "s.count: expected an integer"),
        ({"kind": "poke"}, "s.kind: 'poke' is not valid; valid values: 'push', 'grasp'"),
        ({"modes": ["z"]}, "s.modes: 'z' is not valid; valid values: 'x', 'y'"),
        ({"modes": "x"}, "s.modes: expected a list"),
        ({"flag": "yes"}, "s.flag: expected true or false"),
        ({"inner": {"threshold": 5}}, "s.inner.threshold: 5.0 is out of range"),
        ({"inner": {"thresh": 5}}, "unknown key 's.inner.thresh'"),
    ],
)
def test_errors_name_the_key(raw, message):
    with pytest.raises(ConfigError) as err:
        build_config(Cfg, raw, "s")
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_profiles_and_overrides(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text(
        "a:\n  count: 2\n  inner: {threshold: 0.2}\nprofiles:\n  full:\n"
        "    a: {inner: {threshold: 0.5}}\n"
    )
    assert load_params(p)["a"] == {"count": 2, "inner": {"threshold": 0.2}}
    assert load_params(p, "full")["a"] == {"count": 2, "inner": {"threshold": 0.5}}
    with pytest.raises(ConfigError, match="unknown profile 'huge'; valid profiles: default, full"):
        load_params(p, "huge")
    out = apply_overrides(load_params(p), ["a.inner.threshold=0.3", "a.name=b"], ["a"])
    assert out["a"]["inner"]["threshold"] == 0.3 and out["a"]["name"] == "b"
    with pytest.raises(ConfigError, match="unknown section 'b'; valid sections: a"):
        apply_overrides(load_params(p), ["b.x=1"], ["a"])
    with pytest.raises(ConfigError, match="section.key=value"):
        apply_overrides(load_params(p), ["count"], ["a"])


def test_bad_yaml_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="params file not found"):
        load_params(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_params(bad)


def test_params_hash_changes_with_values_only():
    a = params_hash({"s": Cfg()})
    assert a == params_hash({"s": Cfg()})
    assert a != params_hash({"s": Cfg(count=4)})
    assert a != params_hash({"s": Cfg(inner=Inner(0.06))})


class DirectError(ValueError):
    pass


def test_directly_built_configs_are_checked_like_parsed_ones():
    import dataclasses

    from pipeline.config import Validated, param

    @dataclass(frozen=True)
    class Direct(Validated, section="direct", error=DirectError):
        n: int = param(2, "a count", range=(1, 5))
        pair: tuple[float, float] = param((0.1, 0.2), "two numbers", range=(0.0, 1.0))
        mode: str = param("a", "a mode", choices=("a", "b"))
        inner: Inner = param(Inner(), "nested")

        def check(self):
            if self.n == 4 and self.mode == "b":
                raise DirectError("direct.n=4 needs direct.mode=a")

    assert Direct().n == 2
    assert [f.metadata["help"] for f in dataclasses.fields(Direct)][0] == "a count"
    cases = {
        "direct.n: 9 is out of range; valid range: [1, 5]": {"n": 9},
        "direct.pair: 2.0 is out of range; valid range: [0.0, 1.0]": {"pair": (0.5, 2.0)},
        "direct.pair: expected 2 values, got 1": {"pair": (0.5,)},
        "direct.mode: 'c' is not valid; valid values: 'a', 'b'": {"mode": "c"},
        "direct.n: expected an integer, got 'x'": {"n": "x"},
        "direct.n=4 needs direct.mode=a": {"n": 4, "mode": "b"},
    }
    for message, values in cases.items():
        with pytest.raises(DirectError) as err:
            Direct(**values)
        assert str(err.value) == message
        # the params path gives the same message (as a ConfigError)
        with pytest.raises(ConfigError) as parsed:
            build_config(Direct, values, "direct")
        assert str(parsed.value) == message
    with pytest.raises(DirectError, match="direct.inner.threshold: 2.0 is out of range"):
        build_config(Direct, {"inner": {"threshold": 2.0}}, "direct", error=DirectError)
    with pytest.raises(DirectError, match="direct.n"):
        dataclasses.replace(Direct(), n=0)


@pytest.mark.parametrize(
    "text, message",
    [
        ("a:\n  count: 2\n  count: 3\n", "duplicate key 'count' on line 3 (first on line 2)"),
        ("a: {}\nb: {}\na: {count: 1}\n", "duplicate key 'a' on line 3 (first on line 1)"),
        ("a:\n  inner: {threshold: 0.1, threshold: 0.2}\n", "duplicate key 'threshold' on line 2"),
        (
            "a: {}\nprofiles:\n  full:\n    a: {count: 1}\n    a: {count: 2}\n",
            "duplicate key 'a' on line 5 (first on line 4)",
        ),
    ],
)
def test_duplicate_yaml_keys_are_refused_naming_key_and_line(tmp_path, text, message):
    p = tmp_path / "params.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_params(p, "full" if "profiles" in text else "default")
    assert message in str(err.value) and str(p) in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "text, message",
    [
        ("a: {}\nprofiles:\n  full: [1, 2]\n", "profile 'full' must be a mapping of sections"),
        ("a: {}\nprofiles:\n  full: 3\n", "profile 'full' must be a mapping of sections"),
        ("a: {}\nprofiles:\n  full:\n    a: [1]\n", "profiles.full.a must be a mapping, got list"),
        ("a: {}\nprofiles: [full]\n", "'profiles' must be a mapping of profile names"),
    ],
)
def test_a_profile_that_is_not_a_mapping_is_a_one_line_error(tmp_path, text, message):
    p = tmp_path / "params.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_params(p, "full")


@dataclass(frozen=True)
class WithMap:
    scale: dict[str, int] = field(default_factory=dict)


def test_a_mapping_field_is_read_only_and_reaches_a_worker_process():
    """A ``dict[str, T]`` value is read-only and pickles (a config crosses to spawned
    workers; a MappingProxyType there failed every worker run of the stage)."""
    import pickle

    cfg = build_config(WithMap, {"scale": {"OpenMicrowave": 3}}, "s")
    assert cfg.scale == {"OpenMicrowave": 3} and cfg.scale.get("OpenDoor", 1) == 1
    with pytest.raises(TypeError):
        cfg.scale["OpenDoor"] = 2  # type: ignore[index]
    back = pickle.loads(pickle.dumps(cfg))
    assert back == cfg and dict(back.scale) == {"OpenMicrowave": 3}
    with pytest.raises(ConfigError, match=r"s.scale.OpenDoor: expected an integer"):
        build_config(WithMap, {"scale": {"OpenDoor": "x"}}, "s")
    assert params_hash({"s": {"scale": cfg.scale}}) == params_hash(
        {"s": {"scale": {"OpenMicrowave": 3}}}
    )
