"""The value types and caps every message of the contract shares (``seq``, ``stamp``, names, vectors).

Each is an ``Annotated`` type whose ``Bounds`` the schema and the validator read. Units are SI;
positions in the world frame (= D-H frame 0); quaternions ``wxyz``, scalar first; ``stamp`` Unix
wall-clock seconds.
"""

from __future__ import annotations

from typing import Annotated

from era_common.kinematics import N_JOINTS
from era_common.wire.codec import Bounds

#: Largest ``seq``: what a signed 64-bit counter holds.
MAX_SEQ = 2**63 - 1
#: ``stamp`` range (Unix s): 0 up to 10000-01-01, the end of what clocks and ``strftime`` show.
MAX_STAMP_S = 253_402_300_800.0
#: Strings (characters): names (codes, states, levels, operator ids) and free text (messages: long
#: enough for any reason the server gives, a failed thread's exception included).
MAX_NAME_CHARS = 64
MAX_TEXT_CHARS = 16 * 1024
#: A quaternion on the wire (a tool pose, a camera's) is a unit quaternion to within this.
UNIT_QUATERNION_TOL = 1e-3
#: The image sides a camera attachment may claim (px).
MAX_IMAGE_SIDE_PX = 8192

Seq = Annotated[int, Bounds(minimum=0, maximum=MAX_SEQ)]
#: A hold's id: counted up from 1 by the sim server over its run (a reset does not restart it).
HoldId = Annotated[int, Bounds(minimum=1, maximum=MAX_SEQ)]
Stamp = Annotated[float, Bounds(minimum=0.0, maximum=MAX_STAMP_S)]
Name = Annotated[str, Bounds(min_length=1, max_length=MAX_NAME_CHARS, printable=True)]
Text = Annotated[str, Bounds(max_length=MAX_TEXT_CHARS)]
Vector3 = Annotated[tuple[float, ...], Bounds(length=3)]
QuaternionWxyz = Annotated[tuple[float, ...], Bounds(length=4)]
JointVector = Annotated[tuple[float, ...], Bounds(length=N_JOINTS)]
Pixels = Annotated[int, Bounds(minimum=1, maximum=MAX_IMAGE_SIDE_PX)]
