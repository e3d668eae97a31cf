"""mkdocs hook: the README is the site's home page.

The README links into ``docs/`` (``docs/cli.md``) as GitHub shows it; in the site those
pages sit beside it, so the prefix is dropped. Pages of ``docs/`` that link to
``../README.md`` get the home page.
"""

import re
from pathlib import Path

from mkdocs.structure.files import File


def on_files(files, config):
    readme = Path(config["docs_dir"]).parent / "README.md"
    files.append(File.generated(config, "index.md", content=readme.read_text(encoding="utf-8")))
    return files


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri == "index.md":
        return re.sub(r"\]\(docs/", "](", markdown)
    return re.sub(r"\]\(\.\./README\.md", "](index.md", markdown)
