"""The XCP on CAN part of the A2L (split from :mod:`codegen.a2l`): the slave's protocol parameters as
the firmware implements them, its DAQ event channels, the CAN IDs and bit rate from the DBC, and the
module's IF_DATA XCP made of them.
"""

from __future__ import annotations

from pathlib import Path

# The XCP slave's protocol parameters, as the firmware implements them (firmware/include/dg_xcp.h:
# DG_XCP_MAX_CTO, _MAX_DTO, _MAX_BS, _DAQ_LISTS, _ODT_PAYLOAD, _TS_BYTES, its commands; a change there
# is a change here): XCP 1.0 on classic CAN, one packet per frame, dynamic DAQ lists sampled at one
# event, the control step.
XCP_SLAVE = {
    "version": 0x0100,
    "timeouts_ms": (1000, 2000, 0, 0, 0, 0, 0),  # T1 (commands), T2 (DOWNLOAD_NEXT block), T3..T7 unused
    "max_cto": 8,
    "max_dto": 8,
    # DOWNLOAD and DOWNLOAD_NEXT blocks of at most MAX_BS frames (6 data bytes each, the stage's 256
    # bytes), no minimum separation
    "max_bs": 42, "min_st": 0,
    "optional_cmds": ("GET_COMM_MODE_INFO", "GET_ID", "GET_SEED", "UNLOCK", "SET_MTA", "UPLOAD", "SHORT_UPLOAD",
                      "DOWNLOAD", "DOWNLOAD_NEXT", "SET_DAQ_PTR", "WRITE_DAQ", "SET_DAQ_LIST_MODE",
                      "START_STOP_DAQ_LIST", "START_STOP_SYNCH", "GET_DAQ_PROCESSOR_INFO", "GET_DAQ_RESOLUTION_INFO",
                      "GET_DAQ_EVENT_INFO", "FREE_DAQ", "ALLOC_DAQ", "ALLOC_ODT", "ALLOC_ODT_ENTRY"),
    "daq_lists": 4,            # MAX_DAQ (all dynamic)
    "max_odt_entry_size": 7,   # MAX_DTO - 1 PID byte
    "timestamp_bytes": 4,      # 1 us per tick
}
# the DAQ event channels: (name, short name, number)
EVENTS = (("control step", "ctrl", 0),)
CONTROL_STEP_EVENT = 0
XCP_FRAMES = ("XcpCmd", "XcpRes")  # the DBC's master -> slave and slave -> master frames


def xcp_can(dbc_path: Path) -> dict:
    """The XCP on CAN frame IDs and the bit rate, read from the DBC.

    Raises
    ------
    A2lError
        A DBC without the XCP frames, with frames of another kind, or without a Baudrate.
    """
    import cantools

    from .a2l import A2lError

    try:
        db = cantools.database.load_file(dbc_path, database_format="dbc", strict=True)
        master, slave = (db.get_message_by_name(n) for n in XCP_FRAMES)
    except (OSError, KeyError, ValueError, cantools.database.Error) as exc:
        raise A2lError(f"{dbc_path}: cannot read the XCP frames {', '.join(XCP_FRAMES)}: {exc}") from None
    for m in (master, slave):
        if m.is_extended_frame or m.length != XCP_SLAVE["max_cto"]:
            raise A2lError(f"{dbc_path}: {m.name} must be a standard-ID frame of {XCP_SLAVE['max_cto']} bytes")
    baud = db.buses[0].baudrate if db.buses else None
    if not baud:
        raise A2lError(f"{dbc_path}: no Baudrate attribute: the A2L's BAUDRATE is read from it")
    return {"version": f"0x{XCP_SLAVE['version']:04X}", "master": f"0x{master.frame_id:X}",
            "slave": f"0x{slave.frame_id:X}", "baudrate": int(baud), "master_id": master.frame_id,
            "slave_id": slave.frame_id}


def xcp_if_data(byte_order: str, can: dict) -> dict:
    """The module's IF_DATA XCP: the protocol layer, dynamic DAQ at the events, XCP on CAN."""
    s = XCP_SLAVE
    return {**{k: s[k] for k in ("max_cto", "max_dto", "optional_cmds", "max_bs", "min_st")},
            "version": f"0x{s['version']:04X}", "timeouts_ms": list(s["timeouts_ms"]),
            "byte_order": f"BYTE_ORDER_{byte_order}", "granularity": "ADDRESS_GRANULARITY_BYTE",
            "daq": {"config": "DYNAMIC", "max_daq": s["daq_lists"], "max_event_channel": len(EVENTS), "min_daq": 0,
                    "optimisation": "OPTIMISATION_TYPE_DEFAULT", "address_extension": "ADDRESS_EXTENSION_FREE",
                    "identification": "IDENTIFICATION_FIELD_TYPE_ABSOLUTE",
                    "granularity": "GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE", "max_odt_entry_size": s["max_odt_entry_size"],
                    "overload": "NO_OVERLOAD_INDICATION",
                    "timestamp": {"ticks": 1, "unit": "UNIT_1US",
                                  "size": {1: "SIZE_BYTE", 2: "SIZE_WORD", 4: "SIZE_DWORD"}[s["timestamp_bytes"]]}},
            # TIME_CYCLE 0: the control step follows the crank angle, it has no period
            "events": [{"name": n, "short_name": short, "number": k, "max_daq_list": s["daq_lists"], "time_cycle": 0,
                        "time_unit": 0, "priority": 0} for n, short, k in EVENTS],
            "can": can}
