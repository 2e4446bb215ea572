"""A Foxglove WebSocket viewer written from the protocol's description
(foxglove.sdk.v1, formerly foxglove.websocket.v1) with the websockets package: it subscribes to every channel the
server advertises and counts what arrives (tests/live.rs runs it against `earshot run --live`).

Usage: live_client.py ws://HOST:PORT SECONDS
Prints a JSON report: the advertised channels, the messages per topic, the /earshot/state
rate by the receive clock and by the message timestamps, and the last state message.
"""

import asyncio
import json
import struct
import sys
import time

import websockets


async def main(url, seconds):
    channels = {}
    subs = {}
    counts = {}
    stamps = []
    arrivals = []
    last_state = None
    # The protocol was named foxglove.websocket.v1 and is foxglove.sdk.v1 since the SDK.
    protocols = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
    async with websockets.connect(url, subprotocols=protocols, max_size=None) as ws:
        if ws.subprotocol not in protocols:
            raise SystemExit(f"server chose subprotocol {ws.subprotocol!r}")
        end = None
        while end is None or time.monotonic() < end:
            timeout = 10.0 if end is None else max(0.0, end - time.monotonic())
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout)
            except asyncio.TimeoutError:
                break
            if isinstance(msg, str):
                m = json.loads(msg)
                if m["op"] == "advertise":
                    new = []
                    for c in m["channels"]:
                        channels[c["id"]] = c
                        sid = len(subs) + 1
                        subs[sid] = c
                        new.append({"id": sid, "channelId": c["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    if end is None:
                        end = time.monotonic() + seconds
                continue
            if msg[0] != 0x01:
                continue
            sid, ts = struct.unpack_from("<IQ", msg, 1)
            payload = msg[13:]
            c = subs[sid]
            counts[c["topic"]] = counts.get(c["topic"], 0) + 1
            if c["topic"] == "/earshot/state":
                stamps.append(ts)
                arrivals.append(time.monotonic())
                last_state = json.loads(payload)
    rate_rx = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) if len(arrivals) > 2 else 0.0
    rate_ts = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9) if len(stamps) > 2 else 0.0
    print(json.dumps({
        "channels": {c["topic"]: {"schemaName": c["schemaName"], "encoding": c["encoding"]} for c in channels.values()},
        "counts": counts,
        "state_rate_hz": rate_rx,
        "state_stamp_rate_hz": rate_ts,
        "last_state": last_state,
    }))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit("usage: live_client.py ws://HOST:PORT SECONDS")
    asyncio.run(main(sys.argv[1], float(sys.argv[2])))
