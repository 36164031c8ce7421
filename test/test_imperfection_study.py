"""The imperfection study (quick): every cell runs, the numbers hang together."""
import json

from click.testing import CliRunner

from rps_calib.calibration.studies.imperfection_study import CELLS
from rps_calib.cli import main


def test_quick_imperfection_study_writes_table_targets_and_plot(tmp_path):
    out = CliRunner().invoke(main, ['study', '--imperfections', '--quick', '--out',
                                    str(tmp_path)])
    assert out.exit_code == 0, out.output
    targets = json.loads(out.stdout)['targets']
    study = json.loads((tmp_path / 'imperfections.json').read_text())
    cells = study['cells']
    assert set(cells) == set(CELLS)
    assert all(c['trials'] == 2 and c['refused'] == 0 for c in cells.values())
    assert cells['clean']['effect']['mean'] == 0.0
    # A 2000 ppm leg scale error is large, flagged, named and removed by the extension
    # (through the procedure about 0.3 mm on these two trials: its paths stay inside the
    # stroke, which the closed-form simulation's commanded legs did not).
    big = cells['leg scale 2000 ppm']
    assert big['effect']['mean'] > 0.2 and big['flagged_rate'] == 1.0
    assert big['named_right_rate'] == 1.0 and big['extended_helps_rate'] == 1.0
    assert big['grid24']['max'] < 0.2 < big['grid21']['mean']
    assert targets['realistic_worst_mm'] == max(cells['realistic']['grid21_measuring']['max'],
                                                cells['realistic']['grid21_highest']['max'])
    text = (tmp_path / 'imperfections.md').read_text()
    assert '| leg scale 2000 ppm |' in text and '## Targets' in text
    assert (tmp_path / 'imperfections.png').stat().st_size > 10000
