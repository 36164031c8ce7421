"""``rps-calib study --quick``: the paper's study in a few seconds, with report and plots."""
import json

from click.testing import CliRunner

from rps_calib.cli import main


def test_quick_study_writes_table_and_plots(tmp_path):
    out = CliRunner().invoke(main, ['study', '--quick', '--out', str(tmp_path)])
    assert out.exit_code == 0, out.output
    summary = json.loads(out.stdout)
    assert '(d) 50 records' in out.stderr and 'done in' in out.stderr
    study = json.loads((tmp_path / 'study.json').read_text())
    # (a) uncalibrated random machines miss by millimetres.
    assert 1.0 < study['a']['max_highest'] < 30.0
    assert summary['a']['machines'] == study['a']['machines']
    # (b) noise-free calibration of the paper's practical machine is exact.
    exact = study['b']['cells']['paper (random, 1 plane) | 0']
    assert exact['highest']['max'] < 1e-6 and exact['measuring']['max'] < 1e-6
    # (c) too few records are refused, not fitted.
    assert study['c']['cells']['paper (random, 1 plane) | 5']['refused'] > 0
    # (d) designed poses beat the paper's random ones.
    d = study['d']['cells']
    for machine in ('practical', 'random'):
        designed = d[f'{machine} | designed (I-optimal, 2 planes)']['highest']['mean']
        paper = d[f'{machine} | paper (random, 1 plane)']['highest']['mean']
        assert designed < paper
    targets = study['targets']
    assert targets['fifty_designed_mean_max_mm'] <= targets['fifty_designed_worst_mm']
    assert targets['records_for_worst_within_target'] in [None, *study['c']['counts']]
    text = (tmp_path / 'study.md').read_text()
    assert '| quantity | paper | ours |' in text and '0.2748 ± 0.089' in text
    for name in ('a_nominal.png', 'b_practical_rings.png', 'c_records.png', 'd_fifty.png'):
        assert (tmp_path / name).stat().st_size > 5000
