"""params.yaml and dam.yaml: strict validation with messages that name the key."""

from __future__ import annotations

from pathlib import Path

import pytest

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


def test_the_built_in_defaults_are_params_yaml() -> None:
    """One truth: ``Params()`` (what the library and tests use) is what ``params.yaml`` says."""
    assert load_params(REPO / "params.yaml").model_dump() == Params().model_dump()


def test_loaded_params_remember_their_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _yaml(tmp_path, "transform:\n  height_order: 1\n")
    record = load_params(path).provenance()
    assert record["params_file"] == str(path)
    assert record["params"]["transform"]["height_order"] == 1
    assert Params().provenance()["params_file"] is None
    # named relative to the working directory, it stays so (the same record on every clone)
    monkeypatch.chdir(tmp_path)
    assert load_params(Path(path.name)).provenance()["params_file"] == path.name
