"""Code blocks and tables of the project's Markdown files (README.md, docs/), for the tests that run them.

Parsed by markdown-it (CommonMark with GitHub tables; it comes with rich), not by regular expressions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from markdown_it import MarkdownIt

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Block:
    """A fenced code block: its language, the other words of its info string, its first code line (1-based
    line number in the file) and its text."""

    lang: str
    flags: tuple[str, ...]
    line: int
    code: str


def _tokens(text: str):
    return MarkdownIt("commonmark").enable("table").parse(text)


def code_blocks(text: str, lang: str | None = None) -> list[Block]:
    """The fenced code blocks of a Markdown text in order (only those of ``lang`` if given)."""
    blocks = []
    for tok in _tokens(text):
        if tok.type != "fence":
            continue
        words = tok.info.split()
        block = Block(words[0] if words else "", tuple(words[1:]), tok.map[0] + 2, tok.content)
        if lang is None or block.lang == lang:
            blocks.append(block)
    return blocks


def inline_code(text: str) -> list[str]:
    """The inline code spans (`...`) of a Markdown text, in order (a span may cross a line break)."""
    return [
        child.content
        for tok in _tokens(text)
        if tok.type == "inline"
        for child in tok.children or ()
        if child.type == "code_inline"
    ]


def tables(text: str) -> list[tuple[str, list[list[str]]]]:
    """The tables of a Markdown text: (the heading they stand under, their body rows as lists of the cells'
    source text)."""
    out: list[tuple[str, list[list[str]]]] = []
    heading, rows, row = "", None, None
    toks = _tokens(text)
    for i, tok in enumerate(toks):
        if tok.type == "heading_open":
            heading = toks[i + 1].content
        elif tok.type == "tbody_open":
            rows = []
        elif tok.type == "tbody_close":
            out.append((heading, rows))
            rows = None
        elif tok.type == "tr_open" and rows is not None:
            row = []
        elif tok.type == "tr_close" and rows is not None:
            rows.append(row)
        elif tok.type == "inline" and rows is not None and row is not None and toks[i - 1].type == "td_open":
            row.append(tok.content)
    return out
