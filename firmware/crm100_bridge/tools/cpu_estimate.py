#!/usr/bin/env python3
"""Worst-case CPU per sample of the bridge image, estimated from its disassembly.

Every instruction of each per-sample function is counted as executed (both sides of
every branch: an upper bound), each loop body as many times as its worst-case trip
count below, at 3 cycles per instruction (Cortex-M4: 1 for most, 2 for loads, up to 4
for a taken branch; ART hides the 2 flash wait states on straight code); interrupt entry
and exit cost 12 + 12 cycles (Cortex-M4 Technical Reference Manual, 3.3.1). The polled SPI
transfer also waits for the wire: 48 bits at the SPI clock plus the chip-select delays.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

BOARD = Path(__file__).resolve().parents[1] / "board" / "nucleo_f446re" / "main.c"


def board_define(name: str) -> int:
    """A #define of the board port (the clock, SPI divider and chip-select delay it builds with)."""
    m = re.search(rf"^#define {name} (\d+)u", BOARD.read_text(), re.M)
    if not m:
        raise SystemExit(f"error: no #define {name} in {BOARD} — the estimate reads the board's settings")
    return int(m.group(1))


SYSCLK_HZ = board_define("SYSCLK_HZ")
SPI_HZ = SYSCLK_HZ / 2 ** board_define("SPI_DIV_LOG2")
CS_DELAY_US = float(board_define("CS_DELAY_US"))
CYCLES_PER_INSTRUCTION = 3
INTERRUPT_CYCLES = 24
#: function -> (calls per sample, worst-case trip count of its loops). A function the
#: compiler inlined is absent from the image and counted in its caller, whose trip count
#: is the largest of every loop that may be inlined into it.
PER_SAMPLE = {
    "SysTick_Handler": (1, 1),
    "main": (1, 1),                      # the whole of main, start-up code included: a bound
    "bridge_tick": (1, 20),              # the 20-byte copy into the ring (and anything inlined)
    "bridge_encode_frame": (1, 16),      # the 6-byte copy, Fletcher-16 over 16 bytes if inlined
    "bridge_fletcher16": (1, 16),
    "crm100_checksum": (2, 1),
    "crm100_command": (1, 1),
    "port_time_us": (1, 1),
    "port_spi_transfer": (1, 6),         # 6 bytes; the polling itself is the wire time below
    "port_uart_kick": (1, 1),
    "memset": (1, 6),
    "USART2_IRQHandler": (21, 1),        # one per byte, one to switch the interrupt off
}
INTERRUPTS_PER_SAMPLE = 22


def functions(objdump: str, elf: str) -> dict[str, list[tuple[int, str, str]]]:
    out = subprocess.run([objdump, "-d", "--no-show-raw-insn", elf], check=True, capture_output=True,
                         text=True).stdout
    funcs: dict[str, list[tuple[int, str, str]]] = {}
    current = None
    for line in out.splitlines():
        m = re.match(r"^([0-9a-f]+) <([^>]+)>:$", line)
        if m:
            current = funcs.setdefault(m.group(2).split(".")[0], [])
            continue
        m = re.match(r"^\s+([0-9a-f]+):\s+(\S+)\s*(.*)$", line)
        if m and current is not None:
            current.append((int(m.group(1), 16), m.group(2), m.group(3)))
    return funcs


def _successors(body: list[tuple[int, str, str]]) -> list[list[int]]:
    """Control-flow successors of each instruction (by index in body)."""
    index = {a: i for i, (a, _, _) in enumerate(body)}
    succ: list[list[int]] = []
    for i, (_, op, args) in enumerate(body):
        out: list[int] = []
        base = op.split(".")[0]
        ends = base in ("b", "bx") or (base == "pop" and "pc" in args)
        if not ends and i + 1 < len(body):
            out.append(i + 1)
        if base not in ("bl", "blx", "bx", "bic", "bics") and (base.startswith("b") or base.startswith("cb")):
            m = re.search(r"\b([0-9a-f]+) <", args)
            if m and int(m.group(1), 16) in index:
                out.append(index[int(m.group(1), 16)])
        succ.append(out)
    return succ


def worst_instructions(body: list[tuple[int, str, str]], trips: int) -> int:
    """All instructions once, plus each natural loop's body (trips - 1) more times.

    Loops are the back edges of a depth-first walk from the entry (a reducible CFG, as
    gcc emits); a loop's body is every instruction that reaches the back edge's source
    without passing its header (Aho, Lam, Sethi, Ullman, Compilers, 2nd ed., 9.6.6).
    """
    succ = _successors(body)
    pred: list[list[int]] = [[] for _ in body]
    for i, out in enumerate(succ):
        for j in out:
            pred[j].append(i)
    state = [0] * len(body)          # 0 new, 1 on the DFS stack, 2 done
    back: list[tuple[int, int]] = []
    stack = [(0, iter(succ[0]))]
    state[0] = 1
    while stack:
        node, it = stack[-1]
        nxt = next(it, None)
        if nxt is None:
            state[node] = 2
            stack.pop()
        elif state[nxt] == 1:
            back.append((node, nxt))
        elif state[nxt] == 0:
            state[nxt] = 1
            stack.append((nxt, iter(succ[nxt])))
    n = len(body)
    for src, header in back:
        loop, work = {header, src}, [src]
        while work:
            for p in pred[work.pop()]:
                if p not in loop:
                    loop.add(p)
                    work.append(p)
        n += len(loop) * (trips - 1)
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objdump", default="arm-none-eabi-objdump")
    ap.add_argument("--elf", required=True)
    ap.add_argument("--rate-hz", type=float, default=1000.0)
    a = ap.parse_args()
    funcs = functions(a.objdump, a.elf)
    missing = [f for f in ("bridge_tick", "port_spi_transfer", "USART2_IRQHandler", "SysTick_Handler")
               if f not in funcs]
    if missing:
        print(f"error: {', '.join(missing)} not in {a.elf} — rebuild with `make cross`", file=sys.stderr)
        return 2
    total = 0
    print(f"{'function':<22} {'calls':>5} {'instructions':>12}")
    for name, (calls, trips) in PER_SAMPLE.items():
        if name not in funcs:
            print(f"{name:<22} {calls:>5} {'inlined':>12}")
            continue
        n = calls * worst_instructions(funcs[name], trips)
        total += n
        print(f"{name:<22} {calls:>5} {n:>12}")
    cpu_us = (total * CYCLES_PER_INSTRUCTION + INTERRUPTS_PER_SAMPLE * INTERRUPT_CYCLES) / SYSCLK_HZ * 1e6
    wire_us = 48 / SPI_HZ * 1e6 + 2 * CS_DELAY_US
    period_us = 1e6 / a.rate_hz
    per = cpu_us + wire_us
    print(f"worst case per sample: {total} instructions = {cpu_us:.1f} us of CPU at 84 MHz, "
          f"+ {wire_us:.1f} us polling the SPI wire = {per:.1f} us of {period_us:.0f} us "
          f"({100 * per / period_us:.1f} % of the CPU at {a.rate_hz:g} Hz)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
