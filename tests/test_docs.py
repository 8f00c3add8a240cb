"""The documentation cannot forget a public name, and the HTML repr links to the API pages."""

import importlib
import pkgutil
import re
import sys
from pathlib import Path

import pytest
from sklearn.utils import estimator_html_repr

import sklearn_acil
from sklearn_acil import _doc_link

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs"))
import public_api  # noqa: E402

def _public_modules(package_name):
    """Every importable module of a package whose path has no private part and that has ``__all__``."""
    package = importlib.import_module(package_name)
    names = [package_name]
    for info in pkgutil.walk_packages(package.__path__, prefix=package_name + "."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return [name for name in names if hasattr(importlib.import_module(name), "__all__")]


def test_every_public_module_is_in_the_api_list():
    """Every public module of sklearn_acil; of baselines, the package's own ``__all__``.

    (The method modules of baselines export their loss helpers too, ``baselines.lwf.distillation_loss``
    for one; the reference documents the classifiers that the package exports.)
    """
    package = "sklearn_acil"
    assert "baselines" in {module for module, _, _ in public_api.PUBLIC_MODULES}
    listed = {module for module, _, _ in public_api.PUBLIC_MODULES}
    exported = {
        (name, id(getattr(importlib.import_module(m), name))) for m in listed for name in importlib.import_module(m).__all__
    }
    # A public module counts as listed when a listed module re-exports all its names
    # (baselines.lwf's LwFClassifier is baselines.LwFClassifier).
    missing = sorted(
        module
        for module in _public_modules(package)
        if module not in listed
        and any((n, id(getattr(importlib.import_module(module), n))) not in exported for n in importlib.import_module(module).__all__)
    )
    assert not missing, f"add these modules to docs/public_api.py: {missing}"


def test_every_public_name_is_in_the_api_reference():
    pytest.importorskip("torch")
    reference = public_api.api_reference()
    for module, _, _ in public_api.PUBLIC_MODULES:
        section = reference.split(f".. currentmodule:: {module}\n", 1)[1].split(".. currentmodule::", 1)[0]
        entries = set(re.findall(r"^   (\w+)$", section, re.M))
        assert entries == set(importlib.import_module(module).__all__), module


def test_toctrees_pick_up_new_pages_by_glob():
    for index in ("user_guide/index.rst", "benchmarks/index.rst"):
        text = (ROOT / "docs" / index).read_text()
        assert ":glob:" in text and re.search(r"^   \*$", text, re.M)
        # at least one page is left to the glob, so that it matches something without the new pages
        listed = set(re.findall(r"^   (\w+)$", text, re.M))
        pages = {p.stem for p in (ROOT / "docs" / index).parent.glob("*.md")}
        assert pages - listed


@pytest.mark.parametrize("name", [n for n in sklearn_acil.__all__ if isinstance(getattr(sklearn_acil, n), type)])
def test_estimator_links_to_its_api_page(name, monkeypatch):
    monkeypatch.delenv(_doc_link.DOCS_URL_VARIABLE, raising=False)
    cls = getattr(sklearn_acil, name)
    if name == "IncrementalPipeline":
        estimator = sklearn_acil.make_incremental_pipeline(sklearn_acil.SessionAligner())
    elif name == "OpenSetClassifier":
        estimator = cls(sklearn_acil.ACILClassifier())
    else:
        estimator = cls()
    assert estimator._get_doc_link() == f"../api/generated/sklearn_acil.{name}.html"
    # the page autosummary writes for it
    assert f"   {name}\n" in public_api.api_reference()
    monkeypatch.setenv(_doc_link.DOCS_URL_VARIABLE, "https://example.org/sklearn-acil")
    assert estimator._get_doc_link() == f"https://example.org/sklearn-acil/api/generated/sklearn_acil.{name}.html"


def test_html_repr_of_a_pipeline_links_every_step(monkeypatch):
    monkeypatch.setenv(_doc_link.DOCS_URL_VARIABLE, "file:///site/")
    pipe = sklearn_acil.make_incremental_pipeline(sklearn_acil.SessionAligner(), sklearn_acil.SLAMClassifier())
    links = set(re.findall(r'href="(file:///site/api/generated/[^"#]+)', estimator_html_repr(pipe)))
    assert links == {
        f"file:///site/api/generated/sklearn_acil.{name}.html"
        for name in ("IncrementalPipeline", "SessionAligner", "SLAMClassifier")
    }


def test_a_subclass_elsewhere_gets_no_link():
    class Mine(sklearn_acil.ACILClassifier):
        pass

    assert Mine()._get_doc_link() == ""


def test_package_files_agree_with_pyproject():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "BSD-3-Clause" and project["license-files"] == ["LICENSE"]
    assert (ROOT / "LICENSE").read_text().startswith("BSD 3-Clause License")
    assert set(project["optional-dependencies"]["docs"]) >= {"sphinx>=7.2", "numpydoc>=1.6", "myst-parser>=2.0"}
    citation = (ROOT / "CITATION.cff").read_text()
    assert f"version: {project['version']}" in citation
    assert "Forgetting-Immune and Domain-Robust Lifelong VPR" in citation
    assert all(f"family-names: {name}" in citation for name in ("Tsukahara", "Tanaka", "Hisada"))
    yaml = pytest.importorskip("yaml")
    assert yaml.safe_load(citation)["preferred-citation"]["authors"][0]["family-names"] == "Tsukahara"
