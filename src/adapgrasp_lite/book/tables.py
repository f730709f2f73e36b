"""Tables on the book's pages: the library's Markdown tables, shown as real HTML tables.

The library writes tables as GitHub-style Markdown (`results/<profile>/*.md`, the `markdown`
entries of results). myst-nb renders a cell's `text/markdown` output as CommonMark, which has no
tables, so a `display(Markdown(table))` reached the page as one paragraph of pipes. `Table`
carries both renderings: `text/html` (a `<table>`, which the HTML builder prefers) and
`text/markdown` (what Jupyter and text front-ends show). markdown-it-py, which the book's
toolchain already uses, does the conversion with its GFM table rule.

    from adapgrasp_lite.book import tables
    tables.show(reproduce.to_markdown(res))                 # any Markdown with tables in it
    tables.show_rows(["Method", "GP (%)"], [["AdapGraspNet", 31.7]])
"""
from __future__ import annotations

from adapgrasp_lite.training import results

TABLE_CLASS = "table adapgrasp-table"  # the theme's table style


def to_html(markdown: str) -> str:
    """HTML for Markdown text whose tables become `<table class="table ...">` elements."""
    from markdown_it import MarkdownIt

    html = MarkdownIt("commonmark", {"html": False}).enable("table").render(markdown)
    return html.replace("<table>", f'<table class="{TABLE_CLASS}">')


class Table:
    """A displayable table (or Markdown text with tables): HTML for the book, Markdown for Jupyter."""

    def __init__(self, markdown: str):
        self.markdown = markdown

    def _repr_html_(self) -> str:
        return to_html(self.markdown)

    def _repr_markdown_(self) -> str:
        return self.markdown

    def __repr__(self) -> str:
        return self.markdown


def show(markdown: str) -> None:
    """Display Markdown text (tables included) in a notebook cell as an HTML table."""
    from IPython.display import display

    display(Table(markdown))


def show_rows(header, rows) -> None:
    """Display `header` over `rows` as an HTML table (see `results.markdown_table`)."""
    show(results.markdown_table(header, rows))
