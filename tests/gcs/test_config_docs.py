"""docs/scenarios.md documents every field of the schema, and its example loads (budget < 1 s)."""

import re
from pathlib import Path

from gcs.config import load_scenario
from gcs.config.schema import describe
from gcs.config.spec import ROOT

DOCS = Path(__file__).resolve().parents[2] / "docs" / "scenarios.md"


def test_every_schema_field_is_documented():
    text = DOCS.read_text(encoding="utf-8")
    documented = set(re.findall(r"`([a-z0-9_]+(?:\[\])?(?:\.[a-z0-9_]+(?:\[\])?)*)`", text))
    # Fields listed together ("`mission.phases[].rows`, `cols`, ...") count with their prefix.
    for group in re.findall(r"\| `(mission\.phases\[\]\.)[a-z0-9_]+`((?:, `[a-z0-9_]+`)+)", text):
        documented |= {group[0] + name for name in re.findall(r"`([a-z0-9_]+)`", group[1])}
    missing = sorted({row.path for row in describe(ROOT)} - documented)
    assert not missing, f"undocumented fields: {missing}"


def test_docs_example_loads(tmp_path):
    text = DOCS.read_text(encoding="utf-8")
    example = text.split("## Annotated example")[1].split("```toml")[1].split("```")[0]
    (tmp_path / "patterns").mkdir()
    arch = DOCS.parents[1] / "scenarios" / "patterns" / "arch4.csv"
    (tmp_path / "patterns" / "arch4.csv").write_text(arch.read_text())
    (tmp_path / "example.toml").write_text(example)
    s = load_scenario(tmp_path / "example.toml")
    assert s.fleet.urls[3] == "udpin:127.0.0.1:14543"
    assert s.ceiling_ned_m == -10.0
