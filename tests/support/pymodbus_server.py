"""A plain pymodbus TCP server for the vacuum driver's interoperability test.

Usage: python pymodbus_server.py PORT
Serves unit 1 on 127.0.0.1:PORT with 16 coils and 16 holding/input registers (wire
addresses 0..15), prints "ready" once listening, and exits when its stdin closes (its test ended).
"""

import asyncio
import sys

from pymodbus.datastore import (
    ModbusSequentialDataBlock,
    ModbusServerContext,
    ModbusSlaveContext,
)
from pymodbus.server import ModbusTcpServer


async def main(port: int) -> None:
    # pymodbus 3.8 maps wire address a to block index a + 1; a block from 0 with 17 values
    # serves wire addresses 0..15.
    def block(value):
        return ModbusSequentialDataBlock(0, [value] * 17)

    unit = ModbusSlaveContext(di=block(False), co=block(False), hr=block(0), ir=block(0))
    context = ModbusServerContext(slaves={1: unit}, single=False)
    server = ModbusTcpServer(context, address=("127.0.0.1", port))
    await server.serve_forever(background=True)
    print("ready", flush=True)
    await asyncio.get_running_loop().run_in_executor(None, sys.stdin.read)
    await server.shutdown()


if __name__ == "__main__":
    asyncio.run(main(int(sys.argv[1])))
