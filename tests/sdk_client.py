"""The official DYNAMIXEL SDK as a second client, with timeouts for a loaded test machine.

The SDK waits (LATENCY_TIMER 16 ms) x 2 + 2 ms plus the wire time for a status packet, polling in a
busy loop.  The emulator runs in the same process, so on a loaded 2-core machine the reply can come
later than that although nothing is wrong; the protocol checks stay the same with a longer wait.
"""

from __future__ import annotations

import dynamixel_sdk as sdk

PATIENT_TIMEOUT_MS = 250.0


class PatientPortHandler(sdk.PortHandler):
    def setPacketTimeout(self, packet_length):  # noqa: N802 - the SDK's name
        super().setPacketTimeout(packet_length)
        self.packet_timeout = max(self.packet_timeout, PATIENT_TIMEOUT_MS)
