"""One overwrite policy for every writer of the CLI (issue 22, item 4).

An existing output (a file, or a folder that is not empty) is refused with exit 2 naming
it and ``--force``, before any work, and is left untouched; ``--force`` overwrites it; an
output is staged beside its place and moved there whole, so a failure leaves none.
"""
import click
from click.testing import CliRunner
import pytest

from rps_calib.cli import main
from rps_calib.cli.common import OutputPath, staged_dir, staged_file

OLD = 'old content\n'


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def used_file(path):
    path.write_text(OLD)
    return path


def used_dir(path):
    path.mkdir()
    (path / 'old.txt').write_text(OLD)
    return path


def assert_refused(result, path):
    assert result.exit_code == 2, result.output
    assert str(path) in result.output and '--force' in result.output, result.output


@pytest.fixture(scope='module')
def campaign(tmp_path_factory):
    folder = tmp_path_factory.mktemp('campaign')
    assert run('design', '--poses', 14, '--method', 'doptimal', '--planes', '1015,1215',
               '--seed', 1, '--out', folder / 'poses.csv').exit_code == 0
    result = run('simulate', '--random-machine', 3, '--poses', folder / 'poses.csv',
                 '--seed', 1, '--out', folder / 'm.csv')
    assert result.exit_code == 0, result.output
    return folder


def _file_writers(campaign, sample_bag):
    """(arguments before the output, the output option, arguments after it)."""
    return {
        'design': (['design', '--poses', 6, '--seed', 1], '--out', []),
        'simulate': (['simulate', '--random-machine', 3, '--poses', campaign / 'poses.csv'],
                     '--out', []),
        'simulate --save-truth': (['simulate', '--random-machine', 3, '--poses',
                                   campaign / 'poses.csv', '--out', None], '--save-truth', []),
        'calibrate': (['calibrate', campaign / 'm.csv'], '--out', []),
        'fk': (['fk', 900, 900, 900], '-o', []),
        'ik': (['ik', '--height', 1015, '--tilt', 5, '--azimuth', 0], '-o', []),
        'bag export': (['bag', 'export', sample_bag, '--csv'], '-o', []),
        'qualify': (['qualify', '--repeats', 4], '--out', []),
        'calibrate-to-target': (['calibrate-to-target', '--target', 1, '--random-machine', 1,
                                 '--budget', 12], '--out', []),
        'calibrate-to-target --records': (['calibrate-to-target', '--target', 1,
                                           '--random-machine', 1], '--records', []),
        'calibrate-to-target --plot': (['calibrate-to-target', '--target', 1,
                                        '--random-machine', 1], '--plot', []),
    }


FILE_WRITERS = ['design', 'simulate', 'simulate --save-truth', 'calibrate', 'fk', 'ik',
                'bag export', 'qualify', 'calibrate-to-target',
                'calibrate-to-target --records', 'calibrate-to-target --plot']
#: Forced runs: the writers a few seconds allow (the others share the same code).
FORCED = ['design', 'simulate', 'simulate --save-truth', 'calibrate', 'fk', 'ik',
          'bag export', 'qualify']


def _args(spec, tmp_path, output):
    before, option, after = spec
    before = [tmp_path / 'other.out' if a is None else a for a in before]
    return before + [option, output] + after


@pytest.mark.parametrize('writer', FILE_WRITERS)
def test_an_existing_file_is_refused_and_kept(writer, campaign, sample_bag, tmp_path):
    suffix = {'calibrate': '.yaml', 'qualify': '.json'}.get(writer, '.csv')
    output = used_file(tmp_path / f'out{suffix}')
    result = run(*_args(_file_writers(campaign, sample_bag)[writer], tmp_path, output))
    assert_refused(result, output)
    assert output.read_text() == OLD
    assert sorted(p.name for p in tmp_path.iterdir()) == [output.name]


@pytest.mark.parametrize('writer', FORCED)
def test_force_overwrites_a_file(writer, campaign, sample_bag, tmp_path):
    suffix = {'calibrate': '.yaml', 'qualify': '.json',
              'simulate --save-truth': '.yaml'}.get(writer, '.csv')
    output = used_file(tmp_path / f'out{suffix}')
    result = run(*_args(_file_writers(campaign, sample_bag)[writer], tmp_path, output),
                 '--force')
    assert result.exit_code in (0, 1), result.output   # 1: a fit that did not converge
    assert output.read_text() != OLD and output.stat().st_size > 20
    leftovers = [p.name for p in tmp_path.iterdir() if '.tmp' in p.name]
    assert leftovers == []


def _dir_writers(campaign):
    return {
        'calibrate --report': ['calibrate', campaign / 'm.csv', '--out', None, '--report'],
        'study': ['study', '--quick', '--out'],
        'study --imperfections': ['study', '--imperfections', '--quick', '--out'],
        'acceptance': ['acceptance', '--quick', '--out'],
        'target-study': ['target-study', '--quick', '--out'],
        'live acceptance': ['live', 'acceptance', '--wait', 0.1, '--out'],
    }


@pytest.mark.parametrize('writer', ['calibrate --report', 'study', 'study --imperfections',
                                    'acceptance', 'target-study', 'live acceptance'])
def test_a_used_folder_is_refused_and_kept(writer, campaign, tmp_path):
    folder = used_dir(tmp_path / 'report')
    args = [tmp_path / 'p.yaml' if a is None else a for a in _dir_writers(campaign)[writer]]
    assert_refused(run(*args, folder), folder)
    assert [p.name for p in folder.iterdir()] == ['old.txt']
    assert not (tmp_path / 'p.yaml').exists()


@pytest.mark.parametrize('verb', ['qualify', 'auto-calibrate --target 1', 'calibrate C1'])
def test_live_verbs_refuse_before_reaching_the_suite(verb, tmp_path):
    output = used_file(tmp_path / 'out.yaml')
    result = run('live', *verb.split(), '--wait', 0.1, '--out', output)
    assert_refused(result, output)
    assert output.read_text() == OLD


def test_force_replaces_a_report_folder_whole(campaign, tmp_path):
    folder = used_dir(tmp_path / 'report')
    params = used_file(tmp_path / 'p.yaml')
    result = run('calibrate', campaign / 'm.csv', '--out', params, '--report', folder,
                 '--force')
    assert result.exit_code in (0, 1), result.output
    names = sorted(p.name for p in folder.iterdir())
    assert 'report.md' in names and 'old.txt' not in names
    assert params.read_text() != OLD
    assert sorted(p.name for p in tmp_path.iterdir()) == ['p.yaml', 'report']


def test_an_empty_folder_is_no_used_output(tmp_path):
    folder = tmp_path / 'empty'
    folder.mkdir()
    assert OutputPath(file_okay=False).convert(str(folder), None, None) == str(folder)
    (folder / 'x').touch()
    with pytest.raises(click.BadParameter, match='give --force'):
        OutputPath(file_okay=False).convert(str(folder), None, None)


@pytest.mark.parametrize('replay', [False, True])
def test_the_demo_keeps_its_own_refusal(replay, sample_bag, tmp_path):
    folder = used_dir(tmp_path / 'demo')
    result = run('demo', '--out', folder, *(['--replay', sample_bag] if replay else []))
    assert result.exit_code == 2
    assert 'not an empty directory' in result.output, result.output
    assert [p.name for p in folder.iterdir()] == ['old.txt']


def _commands(group, prefix=''):
    for name, command in group.commands.items():
        if isinstance(command, click.Group):
            yield from _commands(command, f'{prefix}{name} ')
        else:
            yield f'{prefix}{name}', command


def test_every_writer_offers_force():
    writers = 0
    for name, command in _commands(main):
        outputs = [p for p in command.params if isinstance(p.type, OutputPath)
                   and p.type.refuse_existing]
        if outputs:
            writers += 1
            force = [p for p in command.params if p.name == 'force']
            assert force and force[0].is_eager and force[0].is_flag, name
    assert writers >= 15


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    output = used_file(tmp_path / 'set.yaml')
    with pytest.raises(OSError):
        with staged_file(output) as tmp:
            with open(tmp, 'w') as stream:
                stream.write('half')
            raise OSError(28, 'No space left on device')
    assert output.read_text() == OLD
    assert [p.name for p in tmp_path.iterdir()] == ['set.yaml']


def test_a_failed_report_leaves_the_old_folder_and_no_temporary(tmp_path):
    folder = used_dir(tmp_path / 'report')
    with pytest.raises(ValueError):
        with staged_dir(folder) as tmp:
            with open(f'{tmp.path}/report.md', 'w') as stream:
                stream.write('half')
            raise ValueError('plot failed')
    assert [p.name for p in folder.iterdir()] == ['old.txt']
    assert [p.name for p in tmp_path.iterdir()] == ['report']
