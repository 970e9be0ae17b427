"""fcu.mavlink: the MAVLink part shared by the fcu, the sitl plant and the tools.

- ``link``: transports (UDP, TCP), one-datagram-at-a-time frame parsing, sending, endpoints.
- ``signing``: MAVLink 2 signing keys, verification, stamping; ``signing_keys``: its keys and
  flags alone (no pymavlink, for command lines that may not need it).
- ``tlog``: telemetry logs readable by mavlogdump.
- ``outbox``: the bounded queue that keeps file and log I/O off the tick.
- ``parameters``: the one parameter table (name, type, unit, range, description) and the typed
  views that consumers read values through.
- ``paramfile``: QGroundControl ``.params``, ``.parm`` and YAML parameter files.
- ``param_client``: the ground-station half of the parameter protocol (list, set, verify).

May import: ``fcu.math``, ``fcu.design``, pymavlink. Imported by ``fcu``, ``sitl``, ``tools``.
"""
