"""The layer rule of the package (docs/design.md, "Layers"): a module imports only from its own
layer or the layers below it; the envs import only the contract modules, never SB3 or torch."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONTRACTS = ("gbsrl_sb3.layout", "gbsrl_sb3.dataclass_io", "gbsrl_sb3.atomic")
LOW = ("envs", *CONTRACTS)
ALLOWED = {  # layer -> the project modules its files may import (prefixes)
    "gbsrl_sb3.layout": (),
    "gbsrl_sb3.dataclass_io": (),
    "gbsrl_sb3.atomic": (),
    "gbsrl_sb3._moved": (),
    "gbsrl_sb3.__init__": ("gbsrl_sb3._moved",),
    "envs": LOW,
    "gbsrl_sb3.nn": ("gbsrl_sb3.nn", *CONTRACTS),
    "gbsrl_sb3.safety": ("gbsrl_sb3.safety", *CONTRACTS),
    "gbsrl_sb3.vec_env": CONTRACTS,
    "gbsrl_sb3.algos": ("gbsrl_sb3.algos", "gbsrl_sb3.nn", *CONTRACTS),
    "gbsrl_sb3.run": ("gbsrl_sb3.run", "gbsrl_sb3.algos", "gbsrl_sb3.nn", "gbsrl_sb3.safety", "gbsrl_sb3.vec_env",
                      *LOW),
    "gbsrl_sb3.report": ("gbsrl_sb3.report", "gbsrl_sb3.run.rundir", *CONTRACTS),
    "gbsrl_sb3.export": ("gbsrl_sb3.export", "gbsrl_sb3.run", "gbsrl_sb3.safety", *CONTRACTS),
    "gbsrl_sb3.export.sidecar": ("gbsrl_sb3.safety.cblf",),  # read by the runtime: numpy and the screen only
    "gbsrl_sb3.export.runtime": ("gbsrl_sb3.export.sidecar", "gbsrl_sb3.safety.cblf"),  # no torch, no SB3
    "gbsrl_sb3.cli": ("gbsrl_sb3", "envs"),
    "gbsrl_sb3.__main__": ("gbsrl_sb3.cli",),
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts)


def layer_of(module: str) -> str:
    matches = [layer for layer in ALLOWED if module == layer or module.startswith(layer + ".")]
    assert matches, f"{module}: in no layer of ALLOWED; add it to the rule (and to docs/design.md)"
    return max(matches, key=len)


def project_imports(path: Path) -> set[str]:
    """Every gbsrl_sb3 / envs module a file imports, at the top or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found |= {f"{node.module}.{alias.name}" for alias in node.names} if node.module in ("gbsrl_sb3", "envs") \
                else {node.module}
    return {name for name in found if name.split(".")[0] in ("gbsrl_sb3", "envs")}


FILES = sorted([*ROOT.glob("gbsrl_sb3/**/*.py"), *ROOT.glob("envs/**/*.py")])


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_follow_the_layers(path):
    module = module_name(path)
    allowed = ALLOWED[layer_of(module)]
    bad = sorted(name for name in project_imports(path)
                 if not any(name == a or name.startswith(a + ".") for a in allowed))
    assert not bad, f"{module} imports {bad}; its layer {layer_of(module)!r} may import only {allowed}"


def test_the_rule_catches_a_wrong_import(tmp_path):
    """The checker sees function-level imports too (so the test above can fail)."""
    bad = tmp_path / "x.py"
    bad.write_text("def f():\n    from gbsrl_sb3.run.train import train\n    import envs.coop_nav\n")
    assert project_imports(bad) == {"gbsrl_sb3.run.train", "envs.coop_nav"}


@pytest.mark.parametrize("modules, forbidden", [
    ("envs.coop_nav_v0, envs.rendering, envs.irsim, envs.worlds", ("torch", "stable_baselines3", "supersuit")),
    ("gbsrl_sb3.report.tables, gbsrl_sb3.report.plots", ("torch", "stable_baselines3")),
    ("gbsrl_sb3.safety.cblf, gbsrl_sb3.safety.adapter", ("torch", "stable_baselines3", "gymnasium")),
    ("gbsrl_sb3.export.runtime", ("torch", "stable_baselines3", "gymnasium", "envs")),
])
def test_light_layers_load_no_heavy_library(modules, forbidden):
    code = f"import sys\nimport {modules}\nprint([m for m in {forbidden!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", f"importing {modules} loads {out.stdout.strip()}"


# --- names of version 0.1 -------------------------------------------------------------------------
def test_old_module_names_still_import_with_a_warning():
    import importlib

    from gbsrl_sb3.nn.policies import GraphActorCriticPolicy
    from gbsrl_sb3.safety.cblf import CBLFConfig

    for old_name in ("gbsrl_sb3.policies", "gbsrl_sb3.cblf"):  # imported earlier (a 0.1 model's unpickling) or not
        sys.modules.pop(old_name, None)
    with pytest.warns(DeprecationWarning, match=r"gbsrl_sb3\.policies is now gbsrl_sb3\.nn\.policies"):
        old = importlib.import_module("gbsrl_sb3.policies")
    assert old.GraphActorCriticPolicy is GraphActorCriticPolicy  # what a 0.1 model zip names
    with pytest.warns(DeprecationWarning):
        assert importlib.import_module("gbsrl_sb3.cblf").CBLFConfig is CBLFConfig


def test_old_extractor_name_is_a_deprecated_alias():
    from gbsrl_sb3.nn import policies

    with pytest.warns(DeprecationWarning, match="GraphActorExtractor"):
        assert policies.GraphFeaturesExtractor is policies.GraphActorExtractor
    with pytest.raises(AttributeError):
        policies.NoSuchThing  # noqa: B018
