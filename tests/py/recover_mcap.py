"""Reads an MCAP file that was never finished (its writer killed) with the Python mcap
package's stream reader, record by record, until the chunk in progress: what a crash left.

Usage: recover_mcap.py FILE   (prints {"topic": messages, ...} as JSON)
"""

import json
import sys

from mcap.exceptions import McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

counts, topics = {}, {}
try:
    for r in StreamReader(open(sys.argv[1], "rb")).records:
        if isinstance(r, Channel):
            topics[r.id] = r.topic
        elif isinstance(r, Message):
            t = topics[r.channel_id]
            counts[t] = counts.get(t, 0) + 1
except (McapError, EOFError):
    pass  # the truncated tail: the chunk being written when the process died
print(json.dumps(counts))
