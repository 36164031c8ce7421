"""Campaign files: create, record, reload, resume bookkeeping, bad ids and files."""
import json

import pytest

from rps_calib.handoff.campaign_store import CampaignError, CampaignStore


def test_a_campaign_survives_a_reload_with_its_progress(tmp_path):
    store = CampaignStore(tmp_path)
    c = store.create('c-1', [1015.0, 1015.0, 1215.0], [0.1, 0.2, 0.3], [0.0, 1.0, 2.0])
    c.recorded.add(1)
    c.next_index = 2
    c.touch_resolution = 0.0005
    c.save()
    again = store.load('c-1')
    assert again.missing == [0, 2] and again.next_index == 2
    assert again.touch_resolution == 0.0005
    again.extend([1215.0], [0.4], [3.0])
    assert again.missing == [0, 2, 3]
    assert [p.name for p in (tmp_path / 'campaigns').iterdir()] == ['c-1.json']  # no temp


def test_unknown_ids_bad_ids_and_broken_files_are_refused_with_the_reason(tmp_path):
    store = CampaignStore(tmp_path)
    with pytest.raises(CampaignError, match="no stored campaign 'nope'"):
        store.load('nope')
    with pytest.raises(CampaignError, match='letters, digits'):
        store.create('../escape', [1015.0], [0.1], [0.0])
    (tmp_path / 'campaigns').mkdir(exist_ok=True)
    (tmp_path / 'campaigns' / 'bad.json').write_text(json.dumps(
        {'id': 'bad', 'planes': [1015.0], 'tilt': [], 'azimuth': [], 'recorded': [],
         'next_index': 0}))
    with pytest.raises(CampaignError, match='different lengths'):
        store.load('bad')


@pytest.mark.parametrize('campaign_id', ['../../x', 'c-1\n', 'c-1/../../x', '', 'a' * 129,
                                         '.hidden', 'c 1'])
def test_path_like_and_newline_ids_are_refused_and_nothing_is_written(tmp_path, campaign_id):
    # A CollectMeasurements goal resuming '../../x' or an id with a trailing newline ('$'
    # of a regular expression matches before one) must not name a file.
    store = CampaignStore(tmp_path)
    store.create('c-1', [1015.0], [0.1], [0.0])
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob('*'))
    for attempt in (lambda: store.create(campaign_id, [1015.0], [0.1], [0.0]),
                    lambda: store.load(campaign_id)):
        with pytest.raises(CampaignError, match='letters, digits'):
            attempt()
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob('*')) == before


def test_the_refusal_of_a_megabyte_id_quotes_it_clipped(tmp_path):
    with pytest.raises(CampaignError, match='letters, digits') as refused:
        CampaignStore(tmp_path).load('x' * 1_000_000 + '\n')
    assert len(str(refused.value)) < 600


def test_a_non_finite_design_is_never_stored(tmp_path):
    store = CampaignStore(tmp_path)
    with pytest.raises(CampaignError, match='non-finite'):
        store.create('c-inf', [float('inf')], [0.1], [0.0])
    assert not store.exists('c-inf')
    c = store.create('c-ok', [1015.0], [0.1], [0.0])
    before = c.path.read_bytes()
    c.extend([float('nan')], [0.1], [0.0])
    with pytest.raises(CampaignError, match='non-finite'):
        c.save()
    assert c.path.read_bytes() == before
    assert sorted(p.name for p in (tmp_path / 'campaigns').iterdir()) == ['c-ok.json']


@pytest.mark.parametrize('text, reason', [
    ('{"id": "c", "planes": [Infinity], "tilt": [0.1], "azimuth": [0.0], "recorded": [], '
     '"next_index": 0}', 'non-finite'),
    ('{"id": "c", "planes": [NaN], "tilt": [0.1], "azimuth": [0.0], "recorded": [], '
     '"next_index": 0}', 'non-finite'),
    ('{"id": "c", "planes": ["x"], "tilt": [0.1], "azimuth": [0.0], "recorded": [], '
     '"next_index": 0}', 'not a list of numbers'),
    ('{"id": "other", "planes": [1015], "tilt": [0.1], "azimuth": [0.0], "recorded": [], '
     '"next_index": 0}', "is not 'c'"),
    ('{"id": "c", "planes": [1015], "tilt": [0.1], "azimuth": [0.0], "recorded": [5], '
     '"next_index": 0}', 'out of range'),
    ('\x00\x01', 'Expecting value'),
    ('[]', 'list indices'),
])
def test_an_invalid_stored_campaign_is_refused_by_name(tmp_path, text, reason):
    (tmp_path / 'campaigns').mkdir()
    (tmp_path / 'campaigns' / 'c.json').write_text(text)
    with pytest.raises(CampaignError, match=f"stored campaign 'c' cannot be resumed.*{reason}"):
        CampaignStore(tmp_path).load('c')


def test_a_full_disk_leaves_the_old_file_and_no_temporary(tmp_path):
    from tiny_disk import tiny_disk
    with tiny_disk(tmp_path / 'disk', size=64 * 1024) as disk:
        store = CampaignStore(disk.path)
        c = store.create('c-1', [1015.0] * 10, [0.1] * 10, [0.0] * 10)
        before = c.path.read_bytes()
        disk.fill()
        c.extend([1215.0] * 200, [0.2] * 200, [1.0] * 200)
        with pytest.raises(OSError, match='No space left') as info:
            c.save()
        assert info.value.filename == str(c.path)
        assert c.path.read_bytes() == before
        assert sorted(p.name for p in (disk.path / 'campaigns').iterdir()) == ['c-1.json']
        disk.free()
        c.save()
        assert CampaignStore(disk.path).load('c-1').planes[-1] == 1215.0
