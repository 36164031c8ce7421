"""Bad input to ``rps-calib qualify``, ``acceptance`` and ``operator``: exit 2, a message
naming the field and its limit, nothing written (the style of test_cli_bad_input.py)."""
from click.testing import CliRunner
import pytest

from rps_calib.cli import main


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.mark.parametrize('args, texts', [
    (['qualify', '--plane', 5000], ['--plane', '5000 mm is not a plane of the machine',
                                    '1015, 1215 mm']),
    (['qualify', '--plane', 0.5], ['--plane', 'mounted: 1015, 1215 mm']),
    (['qualify', '--tilt', 25], ["'--tilt'", '0.0<=x<=20.0']),
    (['qualify', '--repeats', 3], ["'--repeats'", '4<=x<=1000']),
    (['qualify', '--confidence', 0.9999], ["'--confidence'", '0.5<=x<=0.999']),
    (['acceptance', '--quick', '--cycles', 3], ['--cycles', 'not both']),
    (['acceptance', '--quick', '--limit', '1e300'], ["'--limit'", '0.0<x<=100.0']),
    (['acceptance', '--quick', '--limit', 0], ["'--limit'", '0.0<x<=100.0']),
    (['acceptance', '--cycles', 1], ["'--cycles'", '2<=x<=1000']),
    (['acceptance', '--quick', '--calibrate', 201], ["'--calibrate'", '0<=x<=200']),
    (['acceptance', '--quick', '--calibrate', 3, '--out', 'out'],
     ['--calibrate: 3 poses cannot calibrate', 'measure at least']),
    (['operator', '--bogus'], ["No such option '--bogus'"]),
])
def test_bad_values_exit_2_naming_the_field_and_write_nothing(tmp_path, monkeypatch, args,
                                                              texts):
    monkeypatch.chdir(tmp_path)
    result = run(*args)
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    for text in texts:
        assert text in result.output, result.output
    assert list(tmp_path.iterdir()) == []


def test_a_bad_model_file_is_refused_before_any_work(tmp_path):
    model = tmp_path / 'model.yaml'
    model.write_text('just text\n')
    result = run('acceptance', '--quick', '--model', model, '--out', tmp_path / 'out')
    assert result.exit_code == 2 and '--model' in result.output
    assert 'qualifying' not in result.output          # refused before the qualification
    assert not (tmp_path / 'out').exists()
