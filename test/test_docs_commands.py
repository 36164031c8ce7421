"""Every ``rps-calib`` command shown in README.md and docs/*.md is one the CLI has.

The command lines are taken from the fenced code blocks (``rps-calib ...`` lines, with
``\\`` continuations, and ``make demo ARGS='...'`` as ``rps-calib demo ...``) and from
inline code spans that start with ``rps-calib``. Each is resolved in process through
click's command tree (nothing is run): the subcommand path must exist and every option
shown must be a parameter of that command, so the docs cannot drift from the CLI.
"""
import pathlib
import re
import shlex

import click

from rps_calib.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]

_FENCE = re.compile(r'^```[^\n]*\n(.*?)^```', re.M | re.S)
_INLINE = re.compile(r'`(rps-calib(?: [^`]*)?)`')
_MAKE_DEMO = re.compile(r"make demo ARGS='([^']*)'")
#: A token that is an option name (not a negative number): -h, --out, --out=DIR.
_OPTION = re.compile(r'--?[A-Za-z][\w-]*')


def _blocks(text):
    """Command lines of the fenced code blocks: (line number, command)."""
    found = []
    for block in _FENCE.finditer(text):
        first = text.count('\n', 0, block.start(1)) + 1
        lines = block.group(1).split('\n')
        i = 0
        while i < len(lines):
            line, number = lines[i], first + i
            while line.rstrip().endswith('\\') and i + 1 < len(lines):
                i += 1
                line = line.rstrip()[:-1] + ' ' + lines[i]
            i += 1
            line = re.sub(r'\s#.*$', '', line).strip()
            demo = _MAKE_DEMO.search(line)
            if demo:
                found.append((number, f'rps-calib demo {demo.group(1)}'))
            elif line.startswith('rps-calib'):
                found.append((number, line))
    return found


def _inline(text):
    """Inline code spans naming a command: (line number, command)."""
    found = []
    outside = _FENCE.sub(lambda m: '\n' * m.group().count('\n'), text)   # same line numbers
    for match in _INLINE.finditer(outside):
        found.append((outside.count('\n', 0, match.start()) + 1, match.group(1)))
    for match in _MAKE_DEMO.finditer(text):
        if not text[:match.start()].count('```') % 2:       # outside a fenced block
            found.append((text.count('\n', 0, match.start()) + 1,
                          f'rps-calib demo {match.group(1)}'))
    return found


def command_lines(text):
    """Every ``rps-calib`` command line of a markdown text: (line number, command)."""
    return sorted(set(_blocks(text) + _inline(text)))


def check(command_line):
    """What is wrong with one command line of the docs (empty list: nothing).

    The subcommand path is resolved through :data:`main`'s groups; each option token
    (``--name``, ``--name=value``, ``-x``; square brackets of a usage line stripped) must
    be an option of the resolved command, or ``--help``; the value shown for an option
    with fixed choices must be one of them.
    """
    tokens = [t.strip('[]') for t in shlex.split(command_line)][1:]
    command, path = main, ['rps-calib']
    while isinstance(command, click.Group) and tokens and not tokens[0].startswith('-'):
        name = tokens.pop(0)
        sub = command.get_command(None, name)
        if sub is None:
            return [f'{" ".join(path)}: no subcommand {name!r} '
                    f'(has: {", ".join(sorted(command.list_commands(None)))})']
        command, path = sub, path + [name]
    options = {'--help': None, '-h': None}
    for param in command.params:
        if isinstance(param, click.Option):
            options.update(dict.fromkeys(param.opts + param.secondary_opts, param))
    where, problems = ' '.join(path), []
    for i, token in enumerate(tokens):
        name, _, value = token.partition('=')
        if not _OPTION.fullmatch(name):
            continue
        if name not in options:
            problems.append(f'{where}: no option {name}')
            continue
        param = options[name]
        if param is not None and isinstance(param.type, click.Choice) and not param.is_flag:
            value = value or (tokens[i + 1] if i + 1 < len(tokens) else '')
            if value not in param.type.choices:
                problems.append(f'{where}: {name} {value!r} is not one of '
                                f'{", ".join(param.type.choices)}')
    return problems


def test_the_docs_show_commands():
    shown = {doc.name: command_lines(doc.read_text()) for doc in DOCS}
    assert len(shown['README.md']) >= 3
    assert sum(len(lines) for lines in shown.values()) >= 30


def test_every_command_shown_in_the_docs_exists_with_its_options():
    problems = []
    for doc in DOCS:
        for line, command_line in command_lines(doc.read_text()):
            problems += [f'{doc.relative_to(ROOT)}:{line}: {p}' for p in check(command_line)]
    assert problems == []


def test_the_check_fails_on_what_does_not_exist():
    text = ('Run `rps-calib calibrate m.csv --no-such-option 1` or:\n\n```sh\n'
            'rps-calib bag info BAG        # fine\nrps-calib bag nosuch BAG\n'
            'rps-calib up --nodes driver \\\n    --bogus\n```\n'
            "and make demo ARGS='--time-scale 5 --nonsense'\nthen `rps-calib up --nope`.\n")
    lines = command_lines(text)
    assert [n for n, _ in lines] == [1, 4, 5, 6, 9, 10]
    found = {n: check(c) for n, c in lines}
    assert found[1] == ['rps-calib calibrate: no option --no-such-option']
    assert found[4] == []
    assert found[5][0].startswith("rps-calib bag: no subcommand 'nosuch'")
    assert found[6] == ['rps-calib up: no option --bogus']
    assert found[9] == ['rps-calib demo: no option --nonsense']
    assert found[10] == ['rps-calib up: no option --nope']
    method, = (p for p in main.get_command(None, 'design').params if p.name == 'method')
    assert check('rps-calib design --poses 5 --method nosuch --out p.csv') == [
        f"rps-calib design: --method 'nosuch' is not one of {', '.join(method.type.choices)}"]
    assert check('rps-calib design --poses 5 --method=doptimal --out p.csv') == []
    assert check('rps-calib fk -5 800 800') == []            # a negative number, no option
    assert check('rps-calib up [--machine M.yaml] [--time-scale=K]') == []
