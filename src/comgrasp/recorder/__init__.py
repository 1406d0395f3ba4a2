"""The recording half of comgrasp: :class:`SessionRecorder` is the only writer of session files."""
