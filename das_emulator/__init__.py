"""The emulated data-acquisition box of the SPBS paper (section 3): its hardware (``hardware``),
the device's physics and the operator's hand (``plant``), assembled by ``board.Board``, under
the firmware, the UDP/TCP servers and the command line."""

from das_emulator.board import Board, BoardConfig

__all__ = ["Board", "BoardConfig"]
