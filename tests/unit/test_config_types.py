"""The wrong-type check of overrides (scenegrasp.config_types), on its own: an analytic table of
default / value pairs, accepted and refused, and the override bookkeeping around it."""

from __future__ import annotations

import pytest

from scenegrasp.config import ConfigError, compose_config
from scenegrasp.config_types import (
    ANY,
    BOOL,
    INT,
    NUMBER,
    NUMBER_ARRAY,
    baseline_overrides,
    check_config_types,
    check_override_values,
    kind_of,
    list_of,
    type_name,
    type_problem,
)

# (default, value): the value fits the default's type.
ACCEPTED = [
    (200, 3),
    (200, -1),
    (200, 3.0),  # integral: taken (and written back as 3)
    (200, None),  # null is always a value
    (200, "${seed}"),  # interpolations are left alone
    (0.5, 1),
    (0.5, 0.25),
    (0.5, 1e-3),
    (True, False),
    ([2, 6], [1, 3]),
    ([2, 6], []),
    ([0.6, 0.45], [1, 2.5]),
    ([0.0, 1.0, 0.0], [0, 0, 1]),
    (["laptop", "camera"], ["mug"]),
    (["laptop", "camera"], [1, "x"]),  # items of a list of strings are not checked
    ([], ["anything", 1]),
    ([[480, 640], [240, 320]], [[120, 160]]),
    ({"a": 1, "b": "x"}, {"a": 2}),
    ({"a": 1}, {"a": 2, "new": "x"}),  # keys the default lacks: Hydra's struct check's
    (None, "abc"),  # default null: left alone
    (None, 5),
    ("some/path", 5),  # default a string: left alone
    ("${paths.data_dir}/x", 1.5),
]

# (default, value, words of the message)
REFUSED = [
    (200, "abc", ["takes an integer", "the string 'abc'", "k=200 (the default)"]),
    (200, "3", ["takes an integer", "the string '3'"]),  # quoted: a string
    (200, 2.5, ["takes an integer", "the number 2.5"]),
    (200, True, ["takes an integer", "the boolean true"]),
    (200, [1, 2], ["takes an integer", "the list [1,2]"]),
    (0.5, "abc", ["takes a number", "the string 'abc'", "k=0.5"]),
    (0.5, False, ["takes a number", "the boolean false"]),
    (0.5, {"a": 1}, ["takes a number", "the mapping {a:1}"]),
    (True, "maybe", ["takes true or false", "the string 'maybe'", "k=true"]),
    (True, 1, ["takes true or false", "the number 1"]),
    (False, "yes", ["takes true or false"]),
    ([2, 6], 3, ["takes a list of integers", "the number 3", "k=[2,6]"]),
    ([2, 6], "2,6", ["takes a list of integers", "the string '2,6'"]),
    ([2, 6], [2, "x"], ["takes a list of integers", "item 1 is the string 'x'"]),
    ([2, 6], [2, 6.5], ["item 1 is the number 6.5"]),
    ([0.6, 0.45], [0.6, "a"], ["takes a list of numbers", "item 1"]),
    ([0.6, 0.45], [True, 1.0], ["takes a list of numbers", "item 0 is the boolean true"]),
    ([True, False], [True, "x"], ["takes a list of booleans"]),
    (["laptop"], "laptop", ["takes a list", "the string 'laptop'", "k=[laptop]"]),
    ([], "objects", ["takes a list", "k=[]"]),
    ([[480, 640]], [[120, "x"]], ["takes a list of lists of integers", "item 0"]),
    ([[480, 640]], [120, 160], ["takes a list of lists of integers", "item 0 is the number 120"]),
    ({"rotation_deg": 0.0}, "abc", ["takes a mapping", "e.g. k.rotation_deg=0.0"]),
    ({"rotation_deg": 0.0}, {"rotation_deg": "x"}, ["config key k.rotation_deg", "a number"]),
    ({"a": {"b": 1}}, {"a": {"b": "x"}}, ["config key k.a.b", "an integer"]),
]


@pytest.mark.parametrize(("default", "value"), ACCEPTED, ids=[repr(c) for c in ACCEPTED])
def test_value_of_the_default_type_is_accepted(default, value):
    assert type_problem("k", default, value).problems == []


@pytest.mark.parametrize(("default", "value", "words"), REFUSED,
                         ids=[repr(c[:2]) for c in REFUSED])  # fmt: skip
def test_value_of_another_type_is_refused_naming_key_type_value_and_fix(default, value, words):
    problems = type_problem("k", default, value).problems
    assert len(problems) == 1, problems
    message = problems[0]
    assert message.startswith("config key k"), message
    assert "\n" not in message
    for word in words:
        assert word in message, (word, message)


@pytest.mark.parametrize(
    ("default", "kind"),
    [(True, BOOL), (3, INT), (0.5, NUMBER), ([1, 2], list_of(INT)), ([1, 0.5], list_of(NUMBER)),
     (["a"], list_of(ANY)), ([[1, 2]], list_of(list_of(INT))), (None, ANY), ("x", ANY)],
)  # fmt: skip
def test_kind_of_a_default(default, kind):
    assert kind_of(default) == kind


def test_type_names():
    assert type_name(INT) == "an integer"
    assert type_name(list_of(list_of(NUMBER))) == "a list of lists of numbers"
    assert type_name(NUMBER_ARRAY) == "a list of numbers"


@pytest.mark.parametrize(
    ("key", "value", "ok"),
    [("trainer.devices", "auto", True), ("trainer.devices", [0, 1], True),
     ("trainer.limit_train_batches", 0.25, True), ("trainer.limit_val_batches", "x", False),
     ("trainer.precision", "bf16-mixed", True), ("trainer.max_epochs", 0.5, False)],
)  # fmt: skip
def test_lightning_keys_that_take_several_types(key, value, ok):
    assert (type_problem(key, 1, value).problems == []) is ok


def test_integral_float_is_coerced_and_nested_mappings_are_walked():
    found = check_config_types(
        {"trainer": {"max_epochs": 3.0, "new": "x"}, "added": 1, "seed": 0},
        {"trainer": {"max_epochs": 200}, "seed": 0},
    )
    assert found.problems == []
    assert found.coerced == [("trainer.max_epochs", 3)]


def test_declared_types_of_null_defaults():
    refused = check_config_types({"intrinsics": "abc"}, {"intrinsics": None}, "predict")
    assert "list of numbers ([fx, fy, cx, cy] or a 3x3 K)" in refused.problems[0]
    assert "intrinsics=[591.0125" in refused.problems[0]
    for good in ([1, 2, 3, 4], [[1, 0, 2], [0, 1, 2], [0, 0, 1]], None):
        assert (
            check_config_types({"intrinsics": good}, {"intrinsics": None}, "predict").problems == []
        )
    bad_row = check_config_types({"intrinsics": [[1, 0], []]}, {"intrinsics": None}, "predict")
    assert "item 1" in bad_row.problems[0]
    # another command's null intrinsics is not declared
    assert check_config_types({"intrinsics": "abc"}, {"intrinsics": None}, "eval").problems == []


def test_every_problem_is_on_one_line():
    found = check_config_types({"a": "x", "b": "y"}, {"a": 1, "b": True})
    with pytest.raises(ConfigError) as err:
        found.raise_if_any()
    message = str(err.value)
    assert "\n" not in message and "config key a" in message and "config key b" in message


def test_baseline_keeps_all_but_the_value_overrides():
    overrides = ["trainer=cpu", "trainer.max_epochs=abc", "+foo=1", "++seed=2", "~logger",
                 "hydra.run.dir=x", "experiment/ablation=no_gate", "scene_loss@loss=default"]  # fmt: skip
    kept = baseline_overrides(overrides, {"trainer", "experiment/ablation"})
    assert kept == [["trainer=cpu", "~logger", "hydra.run.dir=x", "experiment/ablation=no_gate",
                     "scene_loss@loss=default"]]  # fmt: skip
    assert baseline_overrides(["trainer=cpu", "+foo=1"], {"trainer"}) is None  # nothing to check
    assert baseline_overrides(["+experiment=x", "seed=1"], {"experiment"}) == [["+experiment=x"]]
    sweeps = baseline_overrides(["trainer=cpu,gpu", "seed=1,2"], {"trainer"})
    assert sweeps == [["trainer=cpu"], ["trainer=gpu"]]


def test_every_value_of_a_sweep_is_checked():
    baseline = {"trainer": {"max_epochs": 200}, "seed": 0, "name": "x"}
    problems = check_override_values(
        ["trainer.max_epochs=1,abc,2.5", "seed=range(0,3)", "name=1,2", "+new=abc"], baseline, ()
    )
    assert len(problems) == 2
    assert "'abc'" in problems[0] and "2.5" in problems[1]


def test_the_configs_of_every_command_pass_their_own_check(tmp_path):
    """A default config, and a preset, against itself: nothing is refused (no false alarms)."""
    for name, overrides in [("train_shapegrasp", ["experiment=stage1_tiny"]),
                            ("train_scenegrasp", ["experiment=stage2_tiny"]),
                            ("generate_scenes", ["scenes=tiny"]), ("eval", []), ("predict", [])]:  # fmt: skip
        cfg = compose_config(name, overrides, output_dir=tmp_path)
        base = compose_config(name, output_dir=tmp_path)
        found = check_config_types(cfg, base, name)
        assert found.problems == [], (name, found.problems)
