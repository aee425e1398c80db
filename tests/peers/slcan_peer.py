#!/usr/bin/env python3
"""Hand-written SLCAN adapter peer (pyserial) with an RMD-X motor id 1 behind it, for
pipescout's tests. Usage: slcan_peer.py PORT. Prints `READY`, then `RX <line>` for every
command line received (without its CR). Answers CR to `C`, `Sn`, `O` and to every frame;
answers motor commands 0x9C, 0xA4, 0x81, 0x80 on id 0x241 with a fixed status: 30 °C,
1.00 A, 10 deg/s, 45 deg. Exits when stdin closes.
"""
import os
import sys
import threading

import serial

port = serial.Serial(sys.argv[1], 115200, timeout=0.05)
STATUS = bytes([30, 100, 0, 10, 0, 45, 0])  # temp, current 0.01 A LE, speed LE, angle LE
stop = threading.Event()


def serve():
    buf = b""
    while not stop.is_set():
        buf += port.read(64)
        while b"\r" in buf:
            line, buf = buf.split(b"\r", 1)
            text = line.decode("ascii", "replace")
            print(f"RX {text}", flush=True)
            out = b"\r"
            if text[:1] == "t" and len(text) >= 5 and text[1:4] == "141":
                n = int(text[4])
                data = bytes.fromhex(text[5:5 + 2 * n])
                cmd = data[0]
                if cmd in (0x9C, 0xA4):
                    reply = bytes([cmd]) + STATUS
                elif cmd in (0x80, 0x81):
                    reply = bytes([cmd]) + bytes(7)
                else:
                    reply = None
                if reply is not None:
                    out += b"t2418" + reply.hex().upper().encode() + b"\r"
            elif text[:1] not in ("C", "S", "O", "t", "T"):
                out = b"\x07"
            port.write(out)
            port.flush()


t = threading.Thread(target=serve, daemon=True)
t.start()
print("READY", flush=True)
sys.stdin.read()
stop.set()
t.join(1)
print("DONE", flush=True)
os._exit(0)
