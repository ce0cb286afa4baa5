"""The flight recorder: every session in MCAP (``era-record``), played back onto Zenoh (``era-replay``)
and served live to Foxglove (``era-foxglove``).

``channels`` says what each key under ``P`` becomes (topic, encoding, schema); ``views`` derives the
Foxglove messages (joint states, frames, scene, log) from the wire's; ``translate`` turns one Zenoh
sample into the records of both; ``tap`` subscribes ``P/**`` on a session and feeds a sink; ``sinks``
writes the records into an MCAP file or onto Foxglove's WebSocket server; ``replay`` reads a file back
onto Zenoh; ``cli`` holds the three programs.
"""
