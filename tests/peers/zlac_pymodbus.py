#!/usr/bin/env python3
"""Independent Modbus RTU peer for pipescout's tests: pymodbus serving the ZLAC8015D register
map (as documented in docs/hardware.md) on a serial port / pty path.

Usage: zlac_pymodbus.py PORT [FAULT_LEFT]
Prints `READY` once serving, then one line per frame received (`RX <hex>`) and per register
write as pymodbus decoded it (`WRITE <fc> <addr> <values>`). Exits when stdin closes.
Behaviour: while enabled (control word 0x08 written) the actual speed (0x20AB/0x20AC, 0.1 rpm)
follows the target speed (0x2088/0x2089, rpm) and the encoders (0x20A7..0x20AA) advance.
"""
import asyncio
import sys
import time

from pymodbus import FramerType
from pymodbus.server import ModbusSerialServer
from pymodbus.simulator import SimData, SimDevice, DataType

BASE = 0x2000
COUNT = 0xC0
state = {"enabled": False, "target": [0, 0], "counts": [0.0, 0.0], "t": time.monotonic()}
fault_left = int(sys.argv[2], 0) if len(sys.argv) > 2 else 0


def s16(v):
    return v - 0x10000 if v >= 0x8000 else v


def u16(v):
    return v & 0xFFFF


async def action(function_code, start_address, address, count, current_registers, set_values):
    def put(reg, value):
        i = reg - start_address
        if 0 <= i < len(current_registers):
            current_registers[i] = u16(value)

    if set_values is not None:
        print(f"WRITE {function_code} 0x{address:04X} {list(set_values)}", flush=True)
        for k, v in enumerate(set_values):
            reg = address + k
            if reg == 0x200E:
                if v == 0x08:
                    state["enabled"] = True
                elif v in (0x05, 0x07):
                    state["enabled"] = False
            if reg in (0x2088, 0x2089):
                state["target"][reg - 0x2088] = s16(int(v))
        return None
    now = time.monotonic()
    dt = now - state["t"]
    state["t"] = now
    for ch in range(2):
        rpm = state["target"][ch] if state["enabled"] else 0
        state["counts"][ch] += rpm / 60.0 * 4096 * dt
        put(0x20AB + ch, rpm * 10)
        c = int(state["counts"][ch]) & 0xFFFFFFFF
        put(0x20A7 + 2 * ch, c >> 16)
        put(0x20A8 + 2 * ch, c & 0xFFFF)
    put(0x20A5, fault_left)
    return None


def trace(sending, data):
    if not sending:
        print(f"RX {data.hex()}", flush=True)
    return data


async def main():
    device = SimDevice(
        id=1,
        simdata=[SimData(BASE, count=COUNT, values=0, datatype=DataType.REGISTERS)],
        action=action,
    )
    server = ModbusSerialServer(
        device,
        framer=FramerType.RTU,
        port=sys.argv[1],
        baudrate=115200,
        trace_packet=trace,
        ignore_missing_devices=True,  # like a real bus: nobody answers an unknown id
    )
    task = asyncio.create_task(server.serve_forever())
    await asyncio.sleep(0.5)
    print("READY", flush=True)
    loop = asyncio.get_running_loop()
    await loop.run_in_executor(None, sys.stdin.read)
    await server.shutdown()
    task.cancel()
    print("DONE", flush=True)


asyncio.run(main())
