"""The bus shell: the DBC contract, E2E supervision, bus selection, the embedded bus, traces."""

from isg_hil.bus.codec import BusContract, ContractError, MessageCodec

__all__ = ["BusContract", "ContractError", "MessageCodec"]
