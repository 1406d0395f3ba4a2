"""Statistics over trials tables: Table 5.1's intervals, best actions (``stats``) and the
audit of a recorded session against its own rules (``audit``)."""
