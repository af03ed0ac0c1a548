"""Replace one marked section of a Markdown file (docs/PERFORMANCE.md), keeping the others."""

from pathlib import Path

END = "<!-- end section -->"


def marker(name: str) -> str:
    return f"<!-- section: {name} -->"


def write_section(path, name: str, body: str):
    """Put ``body`` (without markers) into section ``name`` of the file at ``path``."""
    path = Path(path)
    section = f"{marker(name)}\n{body.rstrip()}\n{END}"
    text = path.read_text() if path.is_file() else "# Performance\n"
    mark = marker(name)
    if mark in text:
        a = text.index(mark)
        b = text.index(END, a) + len(END)
        text = text[:a] + section + text[b:]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    path.write_text(text)
