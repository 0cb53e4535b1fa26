"""The collection server's study config and assignment: counterbalanced condition order, every level's
demonstrations from different people, every planned demonstration owned by exactly one person, stable plans,
and one-line refusals of bad configs and of the command's bad arguments, before any file is written."""

from __future__ import annotations

from collections import Counter

import pytest

from lerobot_blindfold.serve.assignment import condition_order, plan_for, who_plays
from lerobot_blindfold.serve.study import PRESETS, StudyConfig, load_study


def study(**over) -> StudyConfig:
    base = {
        "name": "s", "participants": 6,
        "games": [{"game": "maze", "levels": "10:30", "repeats": 3}, {"game": "heist", "levels": "0:7", "repeats": 2}],
        "conditions": [{"name": "masked", "blindfold": {"type": "local_view"}},
                       {"name": "unmasked", "blindfold": {"type": "none"}}],
    }
    return StudyConfig.from_dict({**base, **over})


def test_counterbalanced_half_play_masked_first() -> None:
    s = study()
    firsts = [plan_for(s, k)[0].condition for k in range(s.participants)]
    assert Counter(firsts) == {"masked": 3, "unmasked": 3}
    assert firsts == ["masked", "unmasked"] * 3  # alternating by join order: any prefix of joiners is balanced
    for k in range(s.participants):  # blocks: every game's first condition block comes whole before the second
        plan = plan_for(s, k)
        for game in ("maze", "heist"):
            conds = [ep.condition for ep in plan if ep.game == game]
            order = [c.name for c in condition_order(s, k)]
            assert conds == sorted(conds, key=order.index)
    fixed = study(order="as_listed")
    assert {plan_for(fixed, k)[0].condition for k in range(6)} == {"masked"}


def test_each_level_demonstrated_by_different_people_and_every_slot_owned_once() -> None:
    s = study()
    owners = who_plays(s)
    for (dataset, level), people in owners.items():
        repeats = 3 if dataset.startswith("maze") else 2
        assert len(people) == repeats and len(set(people)) == repeats, (dataset, level, people)
    levels = {"maze": range(10, 30), "heist": range(7)}
    for dataset in s.dataset_keys():
        game = dataset.split("_")[0]
        assert {lv for (d, lv) in owners if d == dataset} == set(levels[game])  # every level covered
    all_names = Counter((ep.dataset, ep.name) for k in range(6) for ep in plan_for(s, k))
    assert set(all_names.values()) == {1}  # nobody else holds anyone's (level, repeat) in a dataset
    assert len(all_names) == 2 * (20 * 3 + 7 * 2)
    loads = [len(plan_for(s, k)) for k in range(6)]
    assert max(loads) - min(loads) <= 2 * 2 * 2  # within a few levels of each other (7 * 2 heist slots over 6)


def test_within_subject_same_levels_in_each_condition_in_a_shuffled_stable_order() -> None:
    s = study()
    plan = plan_for(s, 4)
    masked = [(ep.level, ep.repeat) for ep in plan if ep.game == "maze" and ep.condition == "masked"]
    unmasked = [(ep.level, ep.repeat) for ep in plan if ep.game == "maze" and ep.condition == "unmasked"]
    assert sorted(masked) == sorted(unmasked) and masked != unmasked  # same levels, another order
    assert plan == plan_for(s, 4)  # the same person always gets the same plan (what resuming relies on)
    assert plan_for(study(seed=1), 4) != plan


def test_presets_load_and_the_paper_preset_is_the_papers_protocol() -> None:
    paper = load_study("paper")
    plan = plan_for(paper, 0)
    assert len(plan) == 2 * 2 * 200  # every maze and heist level, masked and unmasked
    assert load_study("demo").participants == PRESETS["demo"]["participants"]


@pytest.mark.parametrize(("over", "message"), [
    ({"games": [{"game": "maze", "levels": "0:4", "repeats": 7}]}, "repeats=7 needs as many different people"),
    ({"games": [{"game": "peg", "levels": "0:4"}]}, "games[].game='peg' cannot be served"),
    ({"games": [{"game": "maze", "levels": "4:2"}]}, "level range '4:2'"),
    ({"conditions": [{"name": "../x", "blindfold": {"type": "none"}}]}, "conditions[].name='../x'"),
    ({"conditions": [{"name": "a", "blindfold": {"type": "blur"}}]}, "blindfold.type='blur' is not valid"),
    ({"conditions": [{"name": "a", "blindfold": {"type": "local_view", "radius": -1}}]}, "radius=-1"),
    ({"conditions": [{"name": "a", "blindfold": {"type": "none", "radius": 1}}]}, "unknown field(s) ['radius']"),
    ({"order": "random"}, "order='random' is not valid"),
    ({"image_format": "gif"}, "image_format='gif' is not valid"),
    ({"participans": 3}, "unknown field(s) ['participans']"),
    ({"games": [{"game": "maze", "levels": 630}]}, "levels=630 must be a string 'lo:hi'; quote it in YAML"),
    ({"games": [{"game": "maze", "levels": "0:4", "repeats": True}]}, "repeats=True must be an integer"),
    ({"games": {"game": "maze", "levels": "0:4"}}, "games must be a list"),
    ({"max_steps": "500"}, "max_steps='500' must be an integer"),
    ({"keep_failed": "no"}, "keep_failed='no' must be true or false"),
])
def test_bad_study_configs_are_refused_naming_the_field(over, message) -> None:
    with pytest.raises(ValueError, match=None) as err:
        study(**over)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_command_refuses_a_bad_study_or_a_busy_port_before_writing_anything(tmp_path) -> None:
    import socket

    from lerobot_blindfold.serve.cli import main

    (tmp_path / "bad.yaml").write_text("name: pilot\nparticipants: [\n")
    for study, message in [("nope", "--study='nope' is neither a preset"),
                           (str(tmp_path / "bad.yaml"), "is not valid YAML")]:
        with pytest.raises(SystemExit) as err:
            main([f"--study={study}", f"--out={tmp_path / 'out'}"])
        assert message in str(err.value) and "\n" not in str(err.value)
    with socket.create_server(("127.0.0.1", 0)) as busy:
        with pytest.raises(SystemExit, match="cannot listen on --host=127.0.0.1"):
            main(["--study=demo", f"--out={tmp_path / 'out'}", f"--port={busy.getsockname()[1]}"])
    assert not (tmp_path / "out").exists()  # no folder, no tokens, no dataset
