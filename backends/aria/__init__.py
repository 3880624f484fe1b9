"""The ``aria`` backend: robots over the ARCOS/AmigoSH protocol, and the simulator served over it.

- ``codec``: packets, checksums, arguments, SIP/CONFIG/encoder packets, ARIA's pose unwrapping.
- ``transport``: the byte link by URL (``tcp://host:8101``, pyserial URLs, serial devices).
- ``connection``: the client session (handshake, background I/O, motion-command reflection).
- ``backend``: ``AriaBackend``, the ``Backend`` contract on top of a connection.
- ``server``: the robot side, serving a simulated robot to ARIA programs.
- ``serve``: the ``amigo serve`` command.
"""
