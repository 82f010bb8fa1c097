"""The documentation site: every public name of jaxsens on its API page (`mkdocs build --strict`,
which `.ci/run` runs, then renders each one's signature and docstring)."""

import re
from pathlib import Path

import jaxsens as js

DOCS = Path(__file__).parents[1] / "docs"


def test_every_public_name_has_an_entry_on_the_api_page():
    """Every name in `dir(jaxsens)` without a leading underscore, the subpackages too (they are
    attributes once imported), has an entry; and every entry names something jaxsens has."""
    import jaxsens.experiments.paper  # noqa: F401
    import jaxsens.models.viv  # noqa: F401
    import jaxsens.plotting  # noqa: F401

    public = {name for name in dir(js) if not name.startswith("_")}
    entries = re.findall(r"^::: jaxsens\.([\w.]+)$", (DOCS / "api.md").read_text(), re.M)
    listed = {entry.split(".")[0] for entry in entries}
    assert public - listed == set(), "names missing from docs/api.md"
    assert listed <= public, "entries of names jaxsens does not have"


def test_the_site_names_every_page_it_has():
    nav = (DOCS.parent / "mkdocs.yml").read_text()
    pages = {p.name for p in DOCS.glob("*.md")}
    assert all(page in nav for page in pages), pages
