"""asyncio adapters, one per channel: sockets, tasks and timers; parsing is in `protocol`.

* `at.AtChannel`: UDP 5556, the one AT sequence counter, the 30 ms keepalive.
* `navdata.NavdataChannel`: UDP 5554, start handshake, filtering, link-lost.
* `video.VideoChannel`: TCP 5555, reconnect, PaVE framing, decode in a worker thread.
* `streams`: latest-value broadcast and the async streams consumers read.

`ardrone_autoland.drone.Drone` wires them together; most code should use that.
"""
