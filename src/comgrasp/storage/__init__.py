"""The storage layer: how a session lies on disk, shaped like rosbags' storage plugins.

Below both the recorder (which writes sessions) and the analysis (which reads them), it may
import only the shared contracts and ``msgs``:

- :mod:`~comgrasp.storage.layout`: the directory layout (trial file names, suffixes, listing);
- :mod:`~comgrasp.storage.session_dir`: a new, replacing or resumed recording's directory;
- :mod:`~comgrasp.storage.session_lock`: one writer per session (``flock`` on its lock file);
- :mod:`~comgrasp.storage.durable`: fsync'd writes, atomic replacement, durable appends;
- :mod:`~comgrasp.storage.metadata_yaml`: the rosbag2 ``metadata.yaml``;
- :mod:`~comgrasp.storage.trial_index`: the ``trials.jsonl`` listing index;
- :mod:`~comgrasp.storage.fingerprint`: canonical JSON, metadata maps, the session fingerprint;
- :mod:`~comgrasp.storage.mcap_writer`: the one MCAP writer every file we write goes through;
- :mod:`~comgrasp.storage.mcap_records`: MCAP record bodies, parsed strictly;
- :mod:`~comgrasp.storage.mcap_scan`: the linear MCAP scan of a file's bytes (salvage, doctor);
- :mod:`~comgrasp.storage.trial_file`: one trial file read through its index;
- :mod:`~comgrasp.storage.trial_record`: a file's ``comgrasp.trial`` record;
- :mod:`~comgrasp.storage.reader`: a session directory's trial files, listed and opened;
- :mod:`~comgrasp.storage.ownership`: what the recorder may replace or delete;
- :mod:`~comgrasp.storage.doctor`: check every byte of a session and recover what can be.
"""
