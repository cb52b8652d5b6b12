"""params.yaml and dam.yaml: strict validation with messages that name the key."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from pydantic import BaseModel

from damwatch.damconfig import load_dam_config
from damwatch.errors import ConfigError
from damwatch.params import Params, load_params

REPO = Path(__file__).resolve().parents[1]


def _yaml(tmp_path: Path, text: str, name: str = "params.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_the_repository_params_file_is_valid_and_complete() -> None:
    params = load_params(REPO / "params.yaml")
    assert params.model_dump() == Params.model_validate(params.model_dump()).model_dump()
    # every field is written out, so that params.yaml documents every knob
    import yaml

    raw = yaml.safe_load((REPO / "params.yaml").read_text())
    for section, model in Params.model_fields.items():
        assert set(raw[section]) == set(model.annotation.model_fields), section  # type: ignore[union-attr]


def test_unknown_key_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"params.yaml: transform.modle: unknown key"):
        load_params(_yaml(tmp_path, "transform:\n  modle: helmert7\n"))


def test_unknown_section_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="transfrom: unknown key"):
        load_params(_yaml(tmp_path, "transfrom: {}\n"))


def test_bad_value_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"transform\.height_order"):
        load_params(_yaml(tmp_path, "transform:\n  height_order: 3\n"))


def test_fixed_anomaly_refuses_a_height_order(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="fixed_anomaly is a single height offset"):
        load_params(_yaml(tmp_path, "transform:\n  model: fixed_anomaly\n  height_order: 2\n"))
    p = load_params(_yaml(tmp_path, "transform:\n  model: fixed_anomaly\n"))
    assert p.transform.effective_height_order == 0


def test_params_are_frozen() -> None:
    from pydantic import ValidationError

    p = Params()
    with pytest.raises(ValidationError):
        p.transform.model = "helmert7"  # type: ignore[misc]


def test_invalid_yaml_names_the_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="line 2: not valid YAML"):
        load_params(_yaml(tmp_path, "transform:\n  model: : x\n  loss: huber\n"))


DAM = """name: case1
projection: EPSG:4544
gcp_file: gcps.csv
fence_zones:
  - name: crest road
    rule: allowed
    polygon: [[-40, -3], [40, -3], [40, 3], [-40, 3]]
  - name: downstream slope
    rule: alarm
    polygon: [[-40, 3], [40, 3], [40, 40], [-40, 40], [-40, 3]]
    z_max_m: 320
schedule: "0 9 * * 1"
"""


def test_dam_config_reads_and_resolves_the_gcp_file(tmp_path: Path) -> None:
    cfg = load_dam_config(_yaml(tmp_path, DAM, "dam.yaml"))
    assert cfg.name == "case1"
    assert cfg.gcp_file == (tmp_path / "gcps.csv").resolve()
    assert [z.rule for z in cfg.fence_zones] == ["allowed", "alarm"]
    assert cfg.projection_spec == "EPSG:4544"


def test_dam_config_tmerc_projection(tmp_path: Path) -> None:
    cfg = load_dam_config(_yaml(tmp_path, "name: d\nprojection: {lon_0: 105.5, k: 1.0}\n", "dam.yaml"))
    assert cfg.projection_spec == {
        "lon_0": 105.5,
        "lat_0": 0.0,
        "k": 1.0,
        "x_0": 500000.0,
        "y_0": 0.0,
        "ellps": "GRS80",
    }


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("name: d\nprojecton: auto\n", "projecton: unknown key"),
        ("name: ../evil\n", "name"),
        ("name: d\ngcp_file: ../../etc/passwd\n", "leads outside the config's folder"),
        ("name: d\ndata: ../../../../etc\n", "data '../../../../etc' leads outside the config's folder"),
        ("name: d\nschedule: every monday\n", "five-field cron"),
        (
            "name: d\nfence_zones:\n"
            "  - {name: bow, rule: alarm, polygon: [[0, 0], [10, 10], [10, 0], [0, 10]]}\n",
            "zone 'bow': invalid polygon",
        ),
        ("name: d\nfence_zones:\n  - {name: z, rule: maybe, polygon: [[0, 0], [1, 0], [0, 1]]}\n", "rule"),
        (
            "name: d\nfence_zones:\n  - {name: line, rule: warn, polygon: [[0, 0], [1, 1], [2, 2]]}\n",
            "no area|invalid polygon",
        ),
    ],
)
def test_dam_config_errors(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load_dam_config(_yaml(tmp_path, text, "dam.yaml"))


def test_params_yaml_is_written_from_the_models() -> None:
    """One source: the committed ``params.yaml`` is what ``damwatch params --write-defaults``
    writes from the sections' defaults and docstrings (so ``Params()`` is what it says)."""
    from damwatch.params_file import render_params

    assert (REPO / "params.yaml").read_text(encoding="utf-8") == render_params(), (
        "params.yaml is stale: run `damwatch params --write-defaults`"
    )
    assert load_params(REPO / "params.yaml").model_dump() == Params().model_dump()


def _sections(model: type[BaseModel]) -> list[type[BaseModel]]:
    nested = [f.annotation for f in model.model_fields.values()]
    subs = [t for t in nested if isinstance(t, type) and issubclass(t, BaseModel)]
    return [model, *(s for sub in subs for s in _sections(sub))]


def test_every_knob_says_what_it_means() -> None:
    """Each section's docstring documents each of its fields (the comment params.yaml gets),
    and each has a summary line (the section's comment)."""
    from damwatch.params_file import field_docs, section_summary

    for section in _sections(Params)[1:]:
        documented = {n for names in field_docs(section).values() for n in names}
        assert documented == set(section.model_fields), (
            section.__name__,
            documented ^ set(section.model_fields),
        )
        assert section_summary(section), section.__name__


def test_a_rendered_params_file_round_trips_its_values() -> None:
    from damwatch.params_file import field_docs, render_params

    changed = Params().model_copy(
        update={"transform": Params().transform.model_copy(update={"height_order": 1, "f_scale_m": 0.125})}
    )
    text = render_params(changed)
    assert "  height_order: 1" in text and "# " in text
    assert Params.model_validate(yaml.safe_load(text)).model_dump() == changed.model_dump()
    # a docstring entry naming several fields comments the first of them once
    groups = field_docs(type(Params().detect.predict))
    assert ("conf_thres", "iou_thres", "max_det") in groups.values()
    lines = text.splitlines()
    at = next(i for i, line in enumerate(lines) if line.strip().startswith("conf_thres:"))
    assert "#" in lines[at] and "#" not in lines[at + 1] and lines[at + 1].strip().startswith("iou_thres:")


def test_the_params_command_writes_and_checks_the_defaults(tmp_path: Path) -> None:
    from tests.test_cli import damwatch

    shown = damwatch("params", cwd=tmp_path)
    assert shown.returncode == 0 and shown.stdout == (REPO / "params.yaml").read_text(encoding="utf-8")
    target = tmp_path / "p.yaml"
    assert damwatch("params", "--write-defaults", "--file", str(target), cwd=tmp_path).returncode == 0
    assert damwatch("params", "--check", "--file", str(target), cwd=tmp_path).returncode == 0
    target.write_text(target.read_text().replace("height_order: 2", "height_order: 1"))
    stale = damwatch("params", "--check", "--file", str(target), cwd=tmp_path)
    assert stale.returncode == 1 and "run `damwatch params --write-defaults`" in stale.stderr
    assert "Traceback" not in stale.stderr


def test_loaded_params_remember_their_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _yaml(tmp_path, "transform:\n  height_order: 1\n")
    record = load_params(path).provenance()
    assert record["params_file"] == str(path)
    assert record["params"]["transform"]["height_order"] == 1
    assert Params().provenance()["params_file"] is None
    # named relative to the working directory, it stays so (the same record on every clone)
    monkeypatch.chdir(tmp_path)
    assert load_params(Path(path.name)).provenance()["params_file"] == path.name
