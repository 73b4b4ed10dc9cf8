"""CiA 301 / CiA 402, used by both ends of the bus: the master (``drivers.cia402``) and the
twin drive node (``drivers.twin``) import it; it imports neither.

- ``profile``: object indexes, COB-IDs, NMT codes, statusword/controlword tables, EMCY codes.
- ``state_machine``: the CiA 402 device-control state machine (pure logic).
- ``pdo``: PDO mappings read from an object dictionary, packed with precompiled structs.
- ``eds``: loading an EDS into canopen's object dictionary, with :class:`EdsError`.
"""
