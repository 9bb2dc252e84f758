"""A ROS 2 node that sends each point cloud from the camera driver to a Brass service and
publishes what it finds: the poses as ``geometry_msgs/PoseArray`` (stamped with the cloud's
time by the gateway) and the labels as ``std_msgs/String`` (JSON).

    ros2 run ... or:  python3 brass_detector_node.py --ros-args \\
        -p service:=brass/instance_recognition@1.0 -p method:=detect_objects \\
        -p gateway:=http://brass.example.org:8470 -p token:=$BRASS_TOKEN

It needs rclpy (a ROS 2 installation), httpx and msgpack; not Brass itself and no message
conversion: the cloud goes out as the CDR bytes rclpy received, and the poses come back as
CDR bytes that rclpy publishes. ROS is not installed where Brass is developed, so the node
itself is not run there; ``BrassCaller``, which does all the HTTP, is tested against a real
platform (``tests/test_ros_calls.py``).
"""

from __future__ import annotations

import json
import threading
from typing import Any

import httpx
import msgpack

CDR = "application/x-ros2-cdr"


class BrassCaller:
    """One Brass method called with a serialised ROS 2 message as its input."""

    def __init__(self, gateway: str, service: str, method: str, token: str = "",
                 message_type: str = "sensor_msgs/msg/PointCloud2",
                 timeout_s: float = 10.0) -> None:
        ns_name, _, version = service.partition("@")
        self.path = f"/v1/services/{ns_name}/{version or 'latest'}/{method}"
        headers = {"content-type": f"{CDR}; type={message_type}",
                   "accept": "application/x-brass-msgpack; ros=cdr",
                   "x-brass-timeout": f"{timeout_s:g}"}
        if token:
            headers["authorization"] = f"Bearer {token}"
        self.http = httpx.Client(base_url=gateway, headers=headers, timeout=timeout_s + 5)

    def __call__(self, cdr: bytes) -> dict[str, Any]:
        """The method's outputs by name: ROS-typed ones as ``(type, cdr_bytes)``, others
        as plain values. Raises ``RuntimeError`` with the gateway's message on an error."""
        response = self.http.post(self.path, content=cdr)
        if response.status_code != 200:
            raise RuntimeError(f"Brass answered {response.status_code}: {response.text[:300]}")
        outputs = msgpack.unpackb(response.content)["outputs"]
        return {name: (value["ros"]["type"], value["ros"]["data"])
                if isinstance(value, dict) and "ros" in value else value
                for name, value in outputs.items()}


def main() -> None:  # pragma: no cover - needs a ROS 2 installation
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String

    class BrassDetectorNode(Node):
        def __init__(self) -> None:
            super().__init__("brass_detector")
            params = {"gateway": "http://127.0.0.1:8470", "token": "",
                      "service": "brass/instance_recognition@1.0", "method": "detect_objects",
                      "topic": "/camera/depth_registered/points"}
            for name, default in params.items():
                self.declare_parameter(name, default)
            value = {n: self.get_parameter(n).value for n in params}
            self.call = BrassCaller(value["gateway"], value["service"], value["method"],
                                    value["token"])
            self.poses = self.create_publisher(PoseArray, "~/poses", 10)
            self.labels = self.create_publisher(String, "~/labels", 10)
            self.create_subscription(PointCloud2, value["topic"], self.on_cloud, 1)
            self.latest: bytes | None = None
            self.ready = threading.Condition()
            threading.Thread(target=self.serve, daemon=True).start()

        def on_cloud(self, cloud: PointCloud2) -> None:
            with self.ready:  # keep only the newest cloud: never queue stale frames
                self.latest = serialize_message(cloud)
                self.ready.notify()

        def serve(self) -> None:
            while rclpy.ok():
                with self.ready:
                    self.ready.wait_for(lambda: self.latest is not None)
                    cdr, self.latest = self.latest, None
                try:
                    outputs = self.call(cdr)
                except (RuntimeError, httpx.HTTPError) as exc:
                    self.get_logger().warning(str(exc))
                    continue
                self.poses.publish(deserialize_message(outputs["poses"][1], PoseArray))
                self.labels.publish(String(data=json.dumps(outputs["labels"])))

    rclpy.init()
    rclpy.spin(BrassDetectorNode())


if __name__ == "__main__":
    main()
