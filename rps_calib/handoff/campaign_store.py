"""Persistent measurement campaigns: each campaign's design and the poses recorded so far.

One JSON file per campaign, ``<state_dir>/campaigns/<id>.json``, rewritten atomically
(temporary file, fsync, rename) after every record, so that a campaign cut short (driver
fault, controller restart, cancel) can be resumed: a new home on each plane, then only the
poses without a record, the records joining the same campaign with the next indices.

File content (mm, rad)::

    {"id": str, "planes": [mm...], "tilt": [rad...], "azimuth": [rad...],
     "recorded": [pose indices], "next_index": int, "touch_resolution_mm": float}
"""
import json
import math
import os
from pathlib import Path
import re
import tempfile

from rps_calib.model.bounds import clip_text

#: Characters allowed in a campaign id (it names a file).
_ID = re.compile(r'^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$')


class CampaignError(ValueError):
    """A campaign id or file that cannot be used (the message says why)."""


def check_id(campaign_id):
    """Raise :class:`CampaignError` unless ``campaign_id`` can name a campaign file."""
    if not isinstance(campaign_id, str) or not _ID.fullmatch(campaign_id):
        raise CampaignError(f'campaign_id {clip_text(repr(campaign_id))}: expected 1 to 128 '
                            'characters of letters, digits, ".", "_" or "-", not starting '
                            'with "." "_" or "-"')


class Campaign:
    """One campaign's design and progress, kept in its file.

    Attributes
    ----------
    id : str
    planes, tilt, azimuth : list of float
        The design, one entry per pose (mm, rad, rad).
    recorded : set of int
        Poses with a record.
    next_index : int
        Index of the campaign's next record (homes included).
    touch_resolution : float
        mm, of the latest records (nan before any).
    """

    def __init__(self, path, campaign_id, planes, tilt, azimuth, recorded=(), next_index=0,
                 touch_resolution=math.nan):
        self.path = Path(path)
        self.id = campaign_id
        self.planes, self.tilt, self.azimuth = list(planes), list(tilt), list(azimuth)
        self.recorded = set(int(i) for i in recorded)
        self.next_index = int(next_index)
        self.touch_resolution = float(touch_resolution)

    @property
    def missing(self):
        """Pose indices without a record, ascending."""
        return [i for i in range(len(self.planes)) if i not in self.recorded]

    def extend(self, planes, tilt, azimuth):
        """Append poses to the design."""
        self.planes += list(planes)
        self.tilt += list(tilt)
        self.azimuth += list(azimuth)

    def to_dict(self):
        """The file's content."""
        return {'id': self.id, 'planes': self.planes, 'tilt': self.tilt,
                'azimuth': self.azimuth, 'recorded': sorted(self.recorded),
                'next_index': self.next_index,
                'touch_resolution_mm': (None if math.isnan(self.touch_resolution)
                                        else self.touch_resolution)}

    def save(self):
        """Write the file atomically (a crash leaves the old or the new content).

        Raises
        ------
        CampaignError
            A non-finite value in the design or progress (nothing is written).
        OSError
            The write failed (e.g. ENOSPC), ``filename`` = the campaign file; the temporary
            file is removed and the old content stays.
        """
        try:
            text = json.dumps(self.to_dict(), indent=1, allow_nan=False)
        except ValueError:
            raise CampaignError(f'campaign {self.id}: a non-finite value in its design; '
                                'not stored') from None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f'.{self.id}.', suffix='.tmp')
        try:
            with os.fdopen(fd, 'w') as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except BaseException as exc:
            if os.path.exists(tmp):
                os.unlink(tmp)
            if isinstance(exc, OSError) and exc.filename is None:
                raise OSError(exc.errno, exc.strerror, str(self.path)) from exc
            raise


class CampaignStore:
    """The campaigns of a state directory (``<state_dir>/campaigns``)."""

    def __init__(self, state_dir):
        self.dir = Path(state_dir) / 'campaigns'

    def _path(self, campaign_id):
        check_id(campaign_id)
        return self.dir / f'{campaign_id}.json'

    def exists(self, campaign_id):
        """True if the campaign has a file."""
        return self._path(campaign_id).is_file()

    def create(self, campaign_id, planes, tilt, azimuth):
        """A new campaign (saved). A stored campaign of the same id is started over (its
        progress is replaced, as a new campaign under a used id restarts its indices)."""
        path = self._path(campaign_id)
        campaign = Campaign(path, campaign_id, planes, tilt, azimuth)
        campaign.save()
        return campaign

    def load(self, campaign_id):
        """The stored campaign; :class:`CampaignError` if missing or unreadable."""
        path = self._path(campaign_id)
        try:
            data = json.loads(path.read_text(), parse_constant=_refuse_constant)
            n = len(data['planes'])
            if len(data['tilt']) != n or len(data['azimuth']) != n:
                raise ValueError('design arrays of different lengths')
            for name in ('planes', 'tilt', 'azimuth'):
                if not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                           for v in data[name]):
                    raise ValueError(f'{name}: not a list of numbers')
            if data['id'] != campaign_id:
                raise ValueError(f'id {clip_text(repr(data["id"]))} is not {campaign_id!r}')
            recorded = [int(i) for i in data['recorded']]
            if any(not 0 <= i < n for i in recorded) or int(data['next_index']) < 0:
                raise ValueError('recorded poses or next_index out of range')
            resolution = data.get('touch_resolution_mm')
            return Campaign(path, data['id'], data['planes'], data['tilt'], data['azimuth'],
                            recorded, data['next_index'],
                            math.nan if resolution is None else resolution)
        except FileNotFoundError:
            raise CampaignError(f'no stored campaign {campaign_id!r} in {self.dir}') from None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CampaignError(f'stored campaign {campaign_id!r} cannot be resumed: file '
                                f'{path}: {clip_text(str(exc))}') from None


def _refuse_constant(name):
    """``parse_constant`` of the JSON reader: NaN / Infinity are no campaign values."""
    raise ValueError(f'non-finite value {name} in the file')
