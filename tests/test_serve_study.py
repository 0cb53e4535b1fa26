"""The collection server's study config and assignment: nobody plays a level masked after seeing it unmasked
(either rule, over a paper-sized study), counterbalanced condition order, every level's demonstrations from
different people, every planned demonstration owned by exactly one person, stable plans, and one-line refusals
of bad configs and of the command's bad arguments, before any file is written."""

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


def test_disjoint_by_default_each_person_plays_a_level_in_one_condition_only() -> None:
    s = study()
    assert s.levels == "disjoint"  # the default
    for k in range(s.participants):
        plan = plan_for(s, k)
        for game in ("maze", "heist"):
            masked = {ep.level for ep in plan if ep.game == game and ep.condition == "masked"}
            unmasked = {ep.level for ep in plan if ep.game == game and ep.condition == "unmasked"}
            assert masked and unmasked and not masked & unmasked, (k, game)
    assert plan_for(s, 4) == plan_for(s, 4)  # the same person always gets the same plan (what resuming relies on)
    assert plan_for(study(seed=1), 4) != plan_for(s, 4)


def test_masked_first_same_levels_in_each_condition_masked_blocks_first_in_a_shuffled_stable_order() -> None:
    s = study(levels="masked_first")
    for k in range(s.participants):
        plan = plan_for(s, k)
        for game in ("maze", "heist"):
            masked = [(ep.level, ep.repeat) for ep in plan if ep.game == game and ep.condition == "masked"]
            unmasked = [(ep.level, ep.repeat) for ep in plan if ep.game == game and ep.condition == "unmasked"]
            assert sorted(masked) == sorted(unmasked)  # within-subject: the same levels in each condition
            if len(masked) > 2:
                assert masked != unmasked  # in another order
            conds = [ep.condition for ep in plan if ep.game == game]
            assert conds == sorted(conds)  # "masked" < "unmasked": every masked one first
    assert plan_for(s, 4) == plan_for(s, 4)
    assert plan_for(study(levels="masked_first", seed=1), 4) != plan_for(s, 4)


def seen_before(s: StudyConfig) -> list[tuple[int, str, int]]:
    """(participant, game, level) of every masked episode whose level that participant played unmasked before."""
    found = []
    for k in range(s.participants):
        seen: set[tuple[str, int]] = set()
        for ep in plan_for(s, k):
            if s.condition(ep.condition).masked and (ep.game, ep.level) in seen:
                found.append((k, ep.game, ep.level))
            elif not s.condition(ep.condition).masked:
                seen.add((ep.game, ep.level))
    return found


@pytest.mark.parametrize(("rule", "repeats"), [(None, 10), ("disjoint", 10), ("masked_first", 20)])
def test_no_one_plays_a_level_masked_after_seeing_it_unmasked_in_a_paper_sized_study(rule, repeats) -> None:
    """20 people, 200 maze and 200 heist levels, masked and unmasked, counterbalanced (the default order)."""
    over = {"participants": 20, "games": [{"game": "maze", "levels": "0:200", "repeats": repeats},
                                          {"game": "heist", "levels": "0:200", "repeats": repeats}]}
    s = study(**over, **({"levels": rule} if rule else {}))
    assert s.order == "counterbalanced"
    assert seen_before(s) == []
    owners = who_plays(s)  # and every level still gets its demonstrations, each from a different person
    for game in ("maze", "heist"):
        for cond in ("masked", "unmasked"):
            for level in range(200):
                people = owners[(f"{game}_{cond}", level)]
                assert len(people) == len(set(people)) == repeats
    firsts = Counter(plan_for(s, k)[0].condition for k in range(20))
    assert firsts == ({"masked": 10, "unmasked": 10} if s.levels == "disjoint" else {"masked": 20})
    loads = [len(plan_for(s, k)) for k in range(20)]
    assert set(loads) == {2 * 2 * 200 * repeats // 20}  # everyone the same number of levels


def test_two_masked_conditions_are_still_counterbalanced_under_masked_first() -> None:
    conds = [{"name": "local", "blindfold": {"type": "local_view"}}, {"name": "unmasked", "blindfold": {"type": "none"}},
             {"name": "wide", "blindfold": {"type": "local_view", "radius": 0.3}}]
    s = study(conditions=conds, levels="masked_first")
    orders = {tuple(c.name for c in condition_order(s, k)) for k in range(s.participants)}
    assert orders == {("local", "wide", "unmasked"), ("wide", "local", "unmasked")}
    assert seen_before(s) == []


def test_presets_load_and_the_paper_preset_is_the_papers_protocol() -> None:
    paper = load_study("paper")
    plan = plan_for(paper, 0)
    assert len(plan) == 2 * 2 * 200  # every maze and heist level, masked and unmasked
    assert paper.levels == "masked_first" and seen_before(paper) == []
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
    ({"levels": "same"}, "levels='same' is not valid; choose one of ['disjoint', 'masked_first']"),
    ({"participants": 5}, "repeats=3 in 2 conditions needs 6 different people under levels: disjoint"),
    ({"participants": 1, "games": [{"game": "maze", "levels": "0:4"}]}, "participants=1; choose levels: masked_first"),
    ({"recruitment_link": "no"}, "recruitment_link='no' must be true or false"),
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


def test_a_study_folder_from_before_a_setting_existed_is_served_only_as_it_was(tmp_path) -> None:
    """A study.json written before ``recruitment_link`` existed was served with the shared link on: the same
    study is served on. One written before ``levels`` existed gave people the same levels in every condition
    (a counterbalanced one showed some the map first): its plans cannot be continued under a rule, so it is
    refused, naming the setting, before anything is written."""
    import json

    from lerobot_blindfold.serve.server import StudyServer

    s = study()
    for missing, refused in [("recruitment_link", False), ("levels", True)]:
        out = tmp_path / missing
        out.mkdir()
        (out / "study.json").write_text(json.dumps({k: v for k, v in s.to_dict().items() if k != missing}))
        server = StudyServer(s, out)
        if refused:
            with pytest.raises(ValueError, match="written before the study setting 'levels' existed") as err:
                server.open()
            assert "\n" not in str(err.value) and sorted(p.name for p in out.iterdir()) == ["study.json"]
        else:
            server.open().close()
