"""The layer rule of the package (docs/design.md, "Layers"): a module imports only from its own
layer or the layers below it; the envs import only the contract modules, never SB3 or torch."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONTRACTS = ("gbsrl_sb3.layout", "gbsrl_sb3.spec", "gbsrl_sb3.infos", "gbsrl_sb3.dataclass_io", "gbsrl_sb3.atomic")
LOW = ("envs", *CONTRACTS)
STORE = ("gbsrl_sb3.store", *CONTRACTS)
SCREEN_CORE = ("gbsrl_sb3.safety.cblf", "gbsrl_sb3.safety.config")  # numpy (and numba) only
LIVENESS = ("gbsrl_sb3.safety.liveness",)  # numpy and the screen's config only
ALLOWED = {  # layer -> the project modules its files may import (prefixes)
    "gbsrl_sb3.layout": (),
    "gbsrl_sb3.spec": (),
    "gbsrl_sb3.infos": (),
    "gbsrl_sb3.dataclass_io": (),
    "gbsrl_sb3.atomic": (),
    "gbsrl_sb3.__init__": (),
    "gbsrl_sb3.store": STORE,
    "envs": LOW,
    "gbsrl_sb3.nn": ("gbsrl_sb3.nn", *CONTRACTS),
    "gbsrl_sb3.safety": ("gbsrl_sb3.safety", *CONTRACTS),
    "gbsrl_sb3.vec_env": CONTRACTS,
    "gbsrl_sb3.algos": ("gbsrl_sb3.algos", "gbsrl_sb3.nn", *CONTRACTS),
    "gbsrl_sb3.run": ("gbsrl_sb3.run", "gbsrl_sb3.algos", "gbsrl_sb3.nn", "gbsrl_sb3.safety", "gbsrl_sb3.vec_env",
                      "gbsrl_sb3.store", *LOW),
    "gbsrl_sb3.report": ("gbsrl_sb3.report", *STORE),
    "gbsrl_sb3.export": ("gbsrl_sb3.export", "gbsrl_sb3.run", "gbsrl_sb3.safety", *STORE),
    "gbsrl_sb3.export.sidecar": (*SCREEN_CORE, *CONTRACTS),  # read by the runtime: numpy and the screen only
    "gbsrl_sb3.export.runtime": ("gbsrl_sb3.export.sidecar", *SCREEN_CORE, *LIVENESS, *CONTRACTS),  # no torch, no SB3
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
    ("gbsrl_sb3.store.rundir, gbsrl_sb3.store.models, gbsrl_sb3.store.runconfig, gbsrl_sb3.store.records, "
     "gbsrl_sb3.store.diff, gbsrl_sb3.store.provenance",
     ("torch", "stable_baselines3", "gymnasium")),
    ("gbsrl_sb3.safety.cblf, gbsrl_sb3.safety.adapter", ("torch", "stable_baselines3", "gymnasium")),
    ("gbsrl_sb3.export.runtime", ("torch", "stable_baselines3", "gymnasium", "envs")),
])
def test_light_layers_load_no_heavy_library(modules, forbidden):
    code = f"import sys\nimport {modules}\nprint([m for m in {forbidden!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", f"importing {modules} loads {out.stdout.strip()}"


# --- no import hooks ------------------------------------------------------------------------------
def test_importing_the_package_installs_no_import_hook():
    """Compatibility with old files lives where they are read (config.yml, model loading), not in sys.meta_path."""
    code = ("import sys\nbefore = list(sys.meta_path)\nimport gbsrl_sb3, envs.coop_nav_v0, gbsrl_sb3.run.build\n"
            "print([type(f).__module__ for f in sys.meta_path if f not in before and "
            "type(f).__module__.startswith(('gbsrl_sb3', 'envs'))])\nimport gbsrl_sb3.policies")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.stdout.strip() == "[]"
    assert "No module named 'gbsrl_sb3.policies'" in out.stderr


def test_one_version():
    import configparser

    import gbsrl_sb3

    setup = configparser.ConfigParser()
    setup.read(ROOT / "setup.cfg")
    assert setup["metadata"]["version"] == "attr: gbsrl_sb3.__version__"
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert f"## {gbsrl_sb3.__version__}" in changelog
