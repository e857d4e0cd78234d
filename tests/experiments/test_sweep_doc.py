"""docs/sweep.md documents every key of a sweep config, with the code's defaults, and its example is valid."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest
from docblocks import ROOT, code_blocks, tables

from ttjax.experiments.schema import AXES, CONFIG_KEYS, parse_sweep
from ttjax.params import Params
from ttjax.sim.config import SimConfig

DOC = ROOT / "docs" / "sweep.md"
SECTIONS = {"[sweep]": "sweep", "[sim]": "sim", "[params.sim]": "params", "[axes]": "axes"}


def documented(text: str) -> dict[str, dict[str, str]]:
    """{section: {key: default cell}} from the key tables of the doc (a table under a heading naming a section,
    whose first column is a `key`)."""
    out: dict[str, dict[str, str]] = {}
    for heading, rows in tables(text):
        section = next((s for h, s in SECTIONS.items() if h in heading), None)
        if section is None:
            continue
        for row in rows:
            key = row[0].strip("`")
            assert key not in out.setdefault(section, {}), f"{DOC.name}: {section}.{key} documented twice"
            out[section][key] = row[2]
    return out


def literal(cell: str):
    """The TOML value of a default cell (`...`), or None for an unset default (—)."""
    if cell.strip() == "—":
        return None
    assert cell.startswith("`") and cell.endswith("`"), f"default {cell!r}: expected a `TOML literal` or —"
    return tomllib.loads(f"v = {cell.strip('`')}")["v"]


def params_defaults() -> dict[str, object]:
    p = Params()
    return {
        f"{sec.name}.{f.name}": getattr(getattr(p, sec.name), f.name)
        for sec in dataclasses.fields(p)
        for f in dataclasses.fields(getattr(p, sec.name))
    }


@pytest.fixture(scope="module")
def doc() -> dict[str, dict[str, str]]:
    return documented(DOC.read_text())


def test_every_config_key_is_documented_and_nothing_else(doc):
    assert set(doc["sweep"]) == set(CONFIG_KEYS["sweep"])
    assert set(doc["sim"]) == set(CONFIG_KEYS["sim"])
    assert set(doc["axes"]) == set(CONFIG_KEYS["axes"])
    assert set(doc["params"]) == set(params_defaults())


def test_every_simconfig_field_is_a_documented_key(doc):
    # player and estimator are axes (they pick the compiled program per condition); the rest is [sim], but for
    # the planner's PlannerConfig (SimConfig.planner), which a sweep config does not set.
    fields = {f.name for f in dataclasses.fields(SimConfig)} - {"planner"}
    assert fields == set(doc["sim"]) | {"player", "estimator"}
    assert {"player", "estimator"} <= set(doc["axes"])


def test_documented_defaults_are_the_code_defaults(doc):
    sim_defaults = {f.name: f.default for f in dataclasses.fields(SimConfig)}
    for key, cell in doc["sim"].items():
        assert literal(cell) == sim_defaults[key], f"[sim] {key}"
    for key, cell in doc["axes"].items():
        default = AXES[key].default
        assert literal(cell) == (list(default) if isinstance(default, tuple) else default), f"[axes] {key}"
    for key, default in params_defaults().items():
        assert literal(doc["params"][key]) == (list(default) if isinstance(default, tuple) else default), key
    base = parse_sweep({})
    for key in ("name", "mode", "trials", "chunk", "seed"):
        assert literal(doc["sweep"][key]) == getattr(base, key), f"[sweep] {key}"
    assert literal(doc["sweep"]["samples"]) == len(parse_sweep({"sweep": {"mode": "random"}}).conditions)
    assert base.out == f"sweep-results/{base.name}" and "sweep-results/NAME" in DOC.read_text()


def test_complete_example_uses_every_key_and_is_valid():
    examples = code_blocks(DOC.read_text(), "toml")
    data = tomllib.loads(examples[-1].code)  # the last TOML block is the complete example
    for section in ("sweep", "sim", "axes"):
        assert set(data[section]) == set(CONFIG_KEYS[section]), section
    cfg = parse_sweep(data)
    assert len(cfg.conditions) == data["sweep"]["samples"]
    assert cfg.params_sim == {"ball": {"drag": 0.15}, "table": {"z": -0.91}}
    # The dotted-key snippet of the params section is valid too.
    snippet = tomllib.loads(examples[0].code)
    assert parse_sweep(snippet).params_sim == snippet["params"]["sim"]


def test_documented_parser_reads_a_table_per_section():
    # A mutation of the table reader (dropping rows, wrong column) fails here on a known text.
    text = "## `[sim]`\n\n| key | type | default | meaning |\n|---|---|---|---|\n| `dt` | float | `0.002` | tick |\n"
    assert documented(text) == {"sim": {"dt": "`0.002`"}}
    assert literal("`[1.0, 2.0]`") == [1.0, 2.0] and literal("—") is None


def test_readme_links_the_sweep_reference():
    assert "(docs/sweep.md)" in (ROOT / "README.md").read_text()
