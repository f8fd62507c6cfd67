"""MkDocs hooks: the scenario reference and its JSON Schema come from the code, not by hand."""

from __future__ import annotations

import json
from typing import Any

from mkdocs.structure.files import File, Files

MARKER = "<!-- scenario-reference -->"


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    """Put the generated key reference where a page asks for it."""
    if MARKER not in markdown:
        return markdown
    from cmffc.scenario.reference import reference_markdown

    return markdown.replace(MARKER, reference_markdown())


def on_files(files: Files, config: Any, **kwargs: Any) -> Files:
    """Publish the scenario JSON Schema beside the pages, as ``scenario.schema.json``."""
    from cmffc.scenario import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    files.append(File.generated(config, "scenario.schema.json", content=text))
    return files
