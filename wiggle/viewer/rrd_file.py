"""A ``.rrd`` file written here, from Rerun's binary stream, not by Rerun's own file sink.

Rerun's file sink (``RecordingStream.save``, rerun-sdk 0.47) logs a write error (a full disk,
a file-size limit: ``File too large (os error 27)``) and then blocks forever, in native code
where no signal reaches Python: ``wiggle view -o v.rrd`` under ``ulimit -f`` hung and
ignored Ctrl-C. Here the recording goes to Rerun's in-memory binary stream and is written
to the file by Python at :meth:`RrdFile.close`: a failed write is an ``OSError`` naming the
file.

The stream is read once, at the end: each read of it is a whole RRD stream with its own
header and footer, and the viewer reads a file's index from its one footer (a file of
several streams fails to load: "failed to read RRD metadata"). So the recording is held in
memory until then, about its file size (some 60 kB per second of a live session).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from wiggle.viewer.process import flush


class RrdFile:
    """Everything ``rec`` logs from now on, for ``path`` (Rerun's RRD encoding).

    Parameters
    ----------
    rec : a ``rerun.RecordingStream`` with nothing logged yet.
    path : the file to write at :meth:`close` (created or truncated).
    blueprint : the recording's default layout (what ``save`` would store with it).
    """

    def __init__(self, rec: Any, path: str | Path, blueprint: Any = None) -> None:
        self.path = Path(path)
        self._rec = rec
        self._stream = rec.binary_stream()
        if blueprint is not None:
            rec.send_blueprint(blueprint, make_active=False, make_default=True)  # as save()

    def close(self) -> None:
        """Encode everything logged and write it to the file.

        Raises
        ------
        OSError
            when the write fails (the file is then incomplete: the caller removes it).
        ViewerUnavailable
            when Rerun does not encode what was logged in time.
        """
        flush(self._rec)
        data = self._stream.read(flush=False) or b""
        try:
            with open(self.path, "wb") as f:
                f.write(data)
        except OSError as exc:
            if exc.filename is None:
                exc.filename = str(self.path)
            raise
