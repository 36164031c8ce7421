"""The repository is self-contained: no tracked file refers to a path outside it.

A user has the repository only. The model document is ``docs/model.md``; a
reference to a sibling checkout (``../shared``), to this machine's directories
(``/work/``, ``/home/``) or to the model page by another name is a dangling
link for them. Binary files are read as bytes too: the sample bag embeds the
message definitions, comments included. Relative links in markdown must
resolve to a file inside the repository.
"""
import pathlib
import re
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
THIS = pathlib.Path(__file__).resolve().relative_to(ROOT).as_posix()

#: Patterns of references to something outside the repository (bytes, case-sensitive).
OUTSIDE = {
    rb'\.\./shared': 'a sibling checkout',
    rb'(?<![\w.-])/work/': "this machine's work directory",
    rb'(?<![\w.-])/home/\w': 'a home directory',
    rb'(?<![\w/])(?:\.\./)*MODEL\.md': 'the model page outside the repository (docs/model.md)',
    rb'STYLE\.md': 'a style page outside the repository',
    rb'reference/seed-paper': "the paper's text outside the repository",
}


def _tracked():
    try:
        run = subprocess.run(['git', 'ls-files', '-z'], cwd=ROOT, capture_output=True,
                             timeout=60, check=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.fail(f'git ls-files failed in {ROOT}: {exc}')
    return [name for name in run.stdout.decode().split('\0') if name and name != THIS]


def test_no_tracked_file_refers_outside_the_repository():
    problems = []
    for name in _tracked():
        path = ROOT / name
        if not path.is_file():
            continue
        data = path.read_bytes()
        for pattern, what in OUTSIDE.items():
            for match in re.finditer(pattern, data):
                line = data.count(b'\n', 0, match.start()) + 1
                problems.append(f'{name}:{line}: {match.group().decode(errors="replace")} '
                                f'({what})')
    assert problems == []


def test_relative_markdown_links_resolve_inside_the_repository():
    problems = []
    for name in _tracked():
        if not name.endswith('.md'):
            continue
        path = ROOT / name
        for target in re.findall(r'\]\(([^)#\s]+)[^)]*\)', path.read_text()):
            if re.match(r'[a-z]+:', target):          # http:, https:, mailto:
                continue
            resolved = (path.parent / target).resolve()
            if ROOT not in resolved.parents or not resolved.exists():
                problems.append(f'{name}: link {target} does not resolve inside the repository')
    assert problems == []


def test_the_check_sees_what_it_checks():
    assert re.search(list(OUTSIDE)[0], b'see ../shared/x')
    assert re.search(list(OUTSIDE)[3], b'see MODEL.md')
    assert not re.search(list(OUTSIDE)[3], b'see docs/model.md')
    assert 'docs/model.md' in _tracked()
