"""docs/model.md against the code: its tables, constants and worked examples."""
import math
import pathlib
import re

import numpy as np
import pytest

from rps_calib.calibration.accuracy.evaluation import (GRID_AZIMUTH_STEP_DEG, GRID_TILTS_DEG,
                                                       grid_angles)
from rps_calib.calibration.identification.estimate import IdentificationOptions
from rps_calib.calibration.studies.paper_study import PAPER
from rps_calib.io.machine_file import load_machine_file
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, home_legs, inverse
from rps_calib.model.parameters import ANGLE_PARAMS, PARAM_INDEX, PARAM_NAMES, TOLERANCES

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOC = (ROOT / 'docs' / 'model.md').read_text()
NUMBER = r'-?\d+(?:\.\d+)?'


def _section(title):
    start = DOC.index(f'## {title}\n')
    end = DOC.find('\n## ', start + 1)
    return DOC[start:end if end >= 0 else None]


def _table_rows(title):
    """Cells of the body rows of the first table in section ``title``."""
    rows = [line for line in _section(title).splitlines() if line.startswith('|')]
    return [[cell.strip() for cell in re.split(r'(?<!\\)\|', row)[1:-1]] for row in rows[2:]]


def _numbers(text):
    """The numbers of ``text``, names such as ``a1`` or ``F_xy`` left out."""
    text = re.sub(r'[A-Za-z_*]+\d*', ' ', text.replace('−', '-'))
    return [float(x) for x in re.findall(NUMBER, text)]


def _prose(title):
    """Section ``title`` with every run of white space one blank."""
    return ' '.join(_section(title).split())


def test_parameter_table_names_every_parameter_with_its_band_and_unit():
    bands = {}
    for names, _, unit, band in _table_rows('The 21 error parameters'):
        per_axis = dict(re.findall(r'([xyz, ]+): ±(' + NUMBER + ')', band))
        for name in names.replace(',', ' ').split():
            assert unit == ('deg' if name in ANGLE_PARAMS else 'mm'), name
            axis_band = [float(v) for axes, v in per_axis.items() if name[-1] in axes]
            bands[name] = axis_band[0] if axis_band else _numbers(band)[0]
    assert sorted(bands) == sorted(PARAM_NAMES)
    for name, band in bands.items():
        expected = TOLERANCES[PARAM_INDEX[name]]
        expected = math.degrees(expected) if name in ANGLE_PARAMS else expected
        assert band == pytest.approx(expected), name


def test_machine_constants_and_limits():
    geometry, limits = Geometry(), MachineLimits()
    machine = _prose('The machine')
    for text in (f'R = {geometry.base_radius:g} mm', f'r = {geometry.platform_radius:g} mm',
                 f'f = {geometry.focus_offset:g} mm',
                 f'[{limits.stroke_min:g}, {limits.stroke_max:g}] mm',
                 f'±{limits.table_travel:g} mm', f'at most {math.degrees(limits.tilt_max):g}°',
                 f'{geometry.measuring_plane:g}-{geometry.highest_plane:g}'):
        assert text in machine, text
    procedure = _prose('The calibration procedure')
    assert f'h_m = {geometry.measuring_plane:g} mm' in procedure
    assert f'default {IdentificationOptions().z_weight:g}' in procedure


def test_score_grid():
    score = _prose('The accuracy score')
    tilts = ', '.join(f'{t:g}' for t in GRID_TILTS_DEG)
    tilt, _ = grid_angles()
    per_plane = tilt.size
    assert f'θ ∈ {{{tilts}}}°' in score
    assert f'{GRID_AZIMUTH_STEP_DEG:g}° steps' in score
    assert f'({per_plane // len(GRID_TILTS_DEG)} azimuths), {per_plane} targets' in score


def test_worked_examples_are_what_the_code_computes():
    rows = _table_rows('Worked examples (nominal machine)')
    assert len(rows) == 5
    for case, given, result in rows:
        given, result = _numbers(given), _numbers(result)
        if case.startswith('home'):
            np.testing.assert_allclose(home_legs(None, given[0]), result, atol=1e-4)
        elif case == 'IK':
            z, tilt, azimuth = given
            ik = inverse(None, z, axis_from_tilt_azimuth(math.radians(tilt),
                                                         math.radians(azimuth)))
            assert ik.ok.all()
            np.testing.assert_allclose(ik.legs[0], result[:3], atol=1e-4)
            np.testing.assert_allclose(ik.focus[0, :2], result[3:5], atol=1e-4)
        else:
            fk = forward(None, given)
            np.testing.assert_allclose(fk.focus[0], result[:3], atol=1e-4)
            np.testing.assert_allclose(fk.axis[0], result[3:6], atol=1e-6)
            np.testing.assert_allclose(fk.vertices[0, 0], result[6:9], atol=1e-4)


def test_paper_numbers_are_the_ones_the_study_compares_with():
    paper = _prose("The paper's numbers")
    for text in (f'**{PAPER["nominal_max"]:g} mm**', f'**{PAPER["calibrated_20_max"]:g} mm**',
                 f'**{PAPER["improvement"]:g}×**', f'**{PAPER["enough_records"]} records**',
                 '**{:g} ± {:g} mm** on the highest plane'.format(*PAPER['fifty_highest']),
                 '**{:g} ± {:g} mm** on the measuring plane'.format(*PAPER['fifty_measuring'])):
        assert text in paper, text


def test_table_1_machine_is_the_config_file():
    paper = _section("The paper's numbers")
    listed = dict(re.findall(r'\b([a-z]+\d*[a-z]*) (' + NUMBER + ')', paper.split('Table 1')[1]
                             .split('the others 0')[0]))
    machine = load_machine_file(ROOT / 'config' / 'machine_paper_table1.yaml')
    values = machine.parameters.to_dict()
    assert set(listed) == {name for name, value in values.items() if value != 0.0}
    for name, value in listed.items():
        assert values[name] == pytest.approx(float(value)), name
