"""zenoh-ros2-sdk, the independent implementation of rmw_zenoh's wire format the ROS 2 tests check against.

The SDK fetches ``.msg`` files with git at run time, which no machine here can do; it takes a local
``messages_dir`` instead: ``tests/ros2_msgs/<package>/msg/<Type>.msg``, written from ``rosbags``' Jazzy
typestore (``python -m tests.ros2_sdk`` rewrites them; a test checks they are current). The SDK keeps
process-wide singletons (its message registry and one Zenoh session): ``sdk_session`` sets both up
for one router port and closes the session at the end.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path

from ros2_bridge import ros_messages

MSG_DIR = Path(__file__).resolve().parent / "ros2_msgs"
SEPARATOR = "\n" + "=" * 80 + "\n"


def message_types() -> list[str]:
    """The bridge's message types and every type they nest, sorted."""
    store = ros_messages.typestore()
    todo, seen = list(ros_messages.JAZZY_TYPE_HASHES), set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for _field, (node_type, detail) in store.fielddefs[name][1]:
            todo.extend(_nested(node_type.name, detail))
    return sorted(seen)


def _nested(node_type: str, detail) -> list[str]:
    if node_type == "NAME":
        return [detail]
    if node_type in ("ARRAY", "SEQUENCE"):
        (inner_type, inner), _size = detail
        return _nested(inner_type.name, inner)
    return []


def msg_files() -> dict[Path, str]:
    """``{relative path: .msg text}`` of every type in ``message_types()``, as ``rosbags`` writes them."""
    store = ros_messages.typestore()
    out = {}
    for name in message_types():
        package, kind, type_name = name.split("/")
        text = store.generate_msgdef(name, ros_version=2)[0].split(SEPARATOR)[0]
        out[Path(package, kind, f"{type_name}.msg")] = text.rstrip("\n") + "\n"
    return out


def write_msg_files(directory: Path = MSG_DIR) -> None:
    for relative, text in msg_files().items():
        path = directory / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


@contextlib.contextmanager
def sdk_session(router_port: int) -> Iterator[object]:
    """The SDK's process-wide session, connected to ``tcp/127.0.0.1:<router_port>``, with the local
    message definitions; closed (and forgotten by the SDK) on exit."""
    from zenoh_ros2_sdk import ZenohSession, get_registry

    registry = get_registry(str(MSG_DIR))
    if registry.messages_dir != MSG_DIR:
        raise RuntimeError(f"the SDK's registry was made for {registry.messages_dir}, not {MSG_DIR}")
    if ZenohSession._instance is not None:
        raise RuntimeError("an SDK session is open already")
    session = ZenohSession.get_instance("127.0.0.1", router_port)
    try:
        yield session
    finally:
        session.close()
        registry._loaded_types.clear()  # they were registered in the closed session's type store


if __name__ == "__main__":
    write_msg_files()
    print(f"wrote {len(msg_files())} .msg files under {MSG_DIR}", file=sys.stderr)
