"""The ground-station link: MAVLink 2 as ArduSub to QGroundControl and MAVProxy.

``bridge`` (:class:`MavlinkBridge`, what the service and the demo use) composes the two
sides of one boundary (``channel``): ``port`` in the service's process (the loop's hooks,
``snapshot`` in shared memory) and ``core`` in its own process or a thread (``link``,
``signing``, ``telemetry``, ``commands``, ``joystick``, ``params`` and ``param_server``,
``missions``, ``ftp``, ``tlog``, with ``context``, ``validate`` and the pure encoders of
``codec``). docs/mavlink.md has the protocol and the design.
"""
