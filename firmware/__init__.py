"""The target board's firmware (C for AVR), shipped in the wheel as ``batak.firmware`` so
that the emulated board (``batak.board.emulated``) can build it from an installed package.
"""
