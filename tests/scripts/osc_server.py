"""A real OSC client for the end-to-end tests: receives UDP datagrams, decodes them with
python-osc, and writes one JSON line per message: datagram size, bundle or not, address, the
argument type tags and values.

usage: osc_server.py PORTFILE OUTFILE SECONDS
Binds 127.0.0.1:0, writes the port number to PORTFILE, then records until SECONDS pass with no
datagram (after the first one) or 4 * SECONDS in total.
"""
import json
import socket
import sys
import time

from pythonosc import osc_bundle, osc_message, osc_packet


def tag(v):
    if isinstance(v, bool):
        return "T" if v else "F"
    if isinstance(v, int):
        return "i" if -(2**31) <= v < 2**31 else "h"
    if isinstance(v, float):
        return "f"
    if isinstance(v, str):
        return "s"
    return type(v).__name__


def main():
    portfile, outfile, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    with open(portfile + ".tmp", "w") as f:
        f.write(str(sock.getsockname()[1]))
    import os
    os.replace(portfile + ".tmp", portfile)
    start = time.time()
    last = None
    n = 0
    with open(outfile, "w") as out:
        while True:
            now = time.time()
            if now - start > 4 * seconds or (last is not None and now - last > seconds):
                break
            try:
                data, _ = sock.recvfrom(65536)
            except socket.timeout:
                continue
            last = time.time()
            n += 1
            is_bundle = osc_bundle.OscBundle.dgram_is_bundle(data)
            packet = osc_packet.OscPacket(data)
            for m in packet.messages:
                msg = m.message
                out.write(json.dumps({
                    "datagram": n,
                    "size": len(data),
                    "bundle": is_bundle,
                    "address": msg.address,
                    "types": "".join(tag(p) for p in msg.params),
                    "args": list(msg.params),
                }) + "\n")


if __name__ == "__main__":
    main()
