"""MkDocs hook: publish files that live outside ``docs/`` as pages.

The notebooks of ``notebooks/`` and the repository's ``CHANGELOG.md`` stay where they are (no
copies in git); this hook adds each ``notebooks/*.ipynb`` to MkDocs' file collection as
``notebooks/<name>.ipynb`` (before the mkdocs-jupyter plugin turns notebooks into pages) and
``CHANGELOG.md`` as ``changelog.md``, so ``nav`` can list them like any page.
Enabled in ``mkdocs.yml`` with ``hooks: [docs/hooks.py]``.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.config.defaults import MkDocsConfig
from mkdocs.plugins import event_priority
from mkdocs.structure.files import File, Files

#: Repository folder holding the notebooks, relative to mkdocs.yml.
NOTEBOOK_DIR = "notebooks"
#: Single files outside docs/: repository path -> page path in the site.
EXTRA_PAGES = {"CHANGELOG.md": "changelog.md"}


def _root(config: MkDocsConfig) -> Path:
    return Path(config.config_file_path).resolve().parent


def on_config(config: MkDocsConfig) -> MkDocsConfig:
    """Let ``mkdocs serve`` rebuild when a notebook or the changelog changes."""
    root = _root(config)
    for path in [root / NOTEBOOK_DIR, *(root / name for name in EXTRA_PAGES)]:
        if path.exists():
            config.watch.append(str(path))
    return config


# Above the default priority (0) of plugins: the files must exist when mkdocs-jupyter's
# on_files wraps the .ipynb files into pages.
@event_priority(100)
def on_files(files: Files, config: MkDocsConfig) -> Files:
    """Add ``notebooks/*.ipynb`` (sorted) and :data:`EXTRA_PAGES` to the documentation files."""
    root = _root(config)
    for path in sorted((root / NOTEBOOK_DIR).glob("*.ipynb")):
        uri = f"{NOTEBOOK_DIR}/{path.name}"
        if files.get_file_from_path(uri) is None:
            # A real source directory (the repository root), not File.generated: mkdocs-jupyter's
            # wrapper recomputes abs_src_path from src_dir and src_uri.
            files.append(
                File(uri, src_dir=str(root), dest_dir=config.site_dir, use_directory_urls=config.use_directory_urls)
            )
    for name, uri in EXTRA_PAGES.items():
        path = root / name
        if path.is_file() and files.get_file_from_path(uri) is None:
            files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files
