"""The plant link, simlink's side (docs/sitl.md): the lockstep's bookkeeping (``lockstep``), the state datagram
and fc's reply on the wire (``fastlink``), the one compiled exchange over the link's state (``hotpath``), the
general path for whatever that step declines (``general``), the GPS fixes riding in the datagram (``gps``).
``simlink.app.LinkServer`` is the shell around them: the socket, the poll loop, events and the log.
"""
