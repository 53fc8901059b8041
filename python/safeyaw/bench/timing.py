"""Cortex-M4 cycle estimates from the ARM Cortex-M4 TRM instruction timing tables.

The emulator (:mod:`safeyaw.bench.m4`) reports every executed instruction, in order, to
:class:`CycleModel`. The model charges each instruction when the next one is known, so
it can tell a taken branch from a fall-through. These are **estimates** built from the
TRM's zero-wait-state tables (ARM DDI 0439, tables 3-1 and 7-1), not measurements.

Assumptions, stated once:

* ``P`` (pipeline refill after a taken branch or any write to PC) is 1-3 cycles in the
  TRM depending on the target's alignment and width; the model uses **P = 2**
  (:data:`DEFAULT_REFILL`), the middle of that range.
* Zero flash wait states unless a :class:`FlashModel` is given. The crude 5-wait-state
  model charges 5 cycles per 16-byte fetch line that misses a 64-line (1 KB) fully
  associative LRU instruction cache (the STM32F4 ART accelerator), and 5 per 16-byte
  line of *data* read from flash (literal pools, const tables) that misses its 8-line
  data cache. The prefetch buffer is not modelled (sequential code misses are charged
  in full), so the wait-state figure is pessimistic for straight-line code.
* Single stores cost the table's 2 cycles (1 when pipelined after a load), not the
  1 cycle that TRM section 3.3.2 quotes for ``STR Rx,[Ry,#imm]`` into the write buffer:
  the conservative reading. VLDR/VSTR are not pipelined with neighbouring loads.
* One instruction issues at a time and its cost is the TRM count; FPU data hazards,
  the out-of-order completion of VDIV/VSQRT and bus contention of ``LDR Rx,[PC,#imm]``
  are not modelled. The IT instruction is charged 1 cycle (it folds to 0 only after a
  16-bit instruction, which the model ignores). Instructions skipped by a failing IT
  condition execute as 1-cycle NOPs.

Timing table (cycles; N = registers transferred, 32-bit words for FP registers):

=====================================================  ==================================
ALU, MOV/MOVW/MOVT, shifts, compare, bitfield, CLZ ...  1
the same writing PC (``mov pc``, ``add pc``)            1 + P
MUL, MLA, MLS, SMULL, UMULL, SMLAL, UMLAL, DSP MACs     1
SDIV, UDIV                                              2-12: 2 + ceil(quotient bits / 3)
LDR/LDRB/LDRH/LDRSB/LDRSH, STR/STRB/STRH (single)       2, or 1 when pipelined: right after
                                                        a single integer LDR whose
                                                        destination the address does not
                                                        use (TRM 3.3.2)
LDR PC                                                  2 + P
LDRD, STRD                                              3 (1 + N, N = 2)
LDM, STM, PUSH, POP                                     1 + N (+ P when PC is loaded)
B, B<cond>, CBZ, CBNZ                                   1 not taken, 1 + P taken
BL, BX, BLX                                             1 + P
TBB, TBH                                                2 + P
IT, NOP, barriers DMB/DSB                               1 (ISB 1 + P)
VADD, VSUB, VMUL, VNMUL, VABS, VNEG, VCMP, VCVT, VMOV   1
VMLA, VMLS, VNMLA, VNMLS, VFMA, VFMS, VFNMA, VFNMS      3
VDIV, VSQRT                                             14
VLDR, VSTR (.32)                                        2 (.64: 3)
VLDM, VSTM, VPUSH, VPOP                                 1 + N
VMOV one core register <-> S register                   1
VMOV two core registers <-> two S / one D register      2
VMRS, VMSR                                              1
=====================================================  ==================================

Instructions the table does not name cost 1 and are counted in
:attr:`CycleStats.unknown`, so a test can insist that none occur.
"""

from __future__ import annotations

import math
from collections import Counter, OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from capstone import CS_ARCH_ARM, CS_MODE_MCLASS, CS_MODE_THUMB, Cs
from capstone.arm_const import ARM_OP_MEM, ARM_OP_REG, ARM_REG_PC

#: Pipeline refill P in cycles (TRM: 1 to 3).
DEFAULT_REFILL = 2
#: Flash wait states of the STM32F405 at 168 MHz (RM0090 table 10, 2.7-3.6 V).
F405_WAIT_STATES = 5
F405_FLASH = (0x0800_0000, 0x0810_0000)

ALU_1 = frozenset(
    """adc add addw adr and asr bfc bfi bic clz cmn cmp eor lsl lsr mov movs movt movw mvn orn
    orr rbit rev rev16 revsh ror rrx rsb sbc sbfx ssat sub subw teq tst ubfx usat sxtb
    sxth uxtb uxth sxtab sxtah uxtab uxtah sel qadd qsub qdadd qdsub sadd16 sadd8 ssub16
    ssub8 uadd16 uadd8 usub16 usub8 qadd16 qadd8 qsub16 qsub8 shadd16 shadd8 uhadd16
    uhadd8 uqadd16 uqadd8 uqsub16 uqsub8 sasx ssax uasx usax pkhbt pkhtb ssat16 usat16
    sxtb16 uxtb16 sxtab16 uxtab16 usad8 usada8 cpsid cpsie mrs msr""".split()
)
MUL_1 = frozenset(
    """mul mla mls smull umull smlal umlal umaal smulbb smulbt smultb smultt smulwb
    smulwt smlabb smlabt smlatb smlatt smlawb smlawt smlalbb smlalbt smlaltb smlaltt
    smmul smmulr smmla smmlar smmls smmlsr smuad smuadx smusd smusdx smlad smladx smlsd
    smlsdx smlald smlaldx smlsld smlsldx""".split()
)
DIV = frozenset({"sdiv", "udiv"})
LOAD_1 = frozenset({"ldr", "ldrb", "ldrh", "ldrsb", "ldrsh", "ldrex", "ldrexb", "ldrexh"})
LOAD_1 |= frozenset({"ldrt", "ldrbt", "ldrht", "ldrsbt", "ldrsht"})
STORE_1 = frozenset({"str", "strb", "strh", "strex", "strexb", "strexh", "strt", "strbt"})
STORE_1 |= frozenset({"strht"})
DUAL = frozenset({"ldrd", "strd"})
MULTI = frozenset({"ldm", "ldmdb", "ldmia", "stm", "stmdb", "stmia", "push", "pop"})
BRANCH_COND = frozenset({"b", "cbz", "cbnz"})
BRANCH_ALWAYS = frozenset({"bl", "bx", "blx"})
TABLE_BRANCH = frozenset({"tbb", "tbh"})
MISC_1 = frozenset({"hint", "nop", "dmb", "dsb", "yield", "sev", "wfi", "wfe", "bkpt", "svc"})
FP_1 = frozenset(
    """vadd vsub vmul vnmul vabs vneg vcmp vcmpe vcvt vcvtr vcvtb vcvtt vmrs vmsr fmstat
    fconsts fconstd""".split()
)
FP_MAC = frozenset({"vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms"})
FP_LONG = {"vdiv": 14, "vsqrt": 14}
FP_LDST = frozenset({"vldr", "vstr"})
FP_MULTI = frozenset({"vldmia", "vldmdb", "vstmia", "vstmdb", "vldm", "vstm", "vpush", "vpop"})


@dataclass(frozen=True)
class Decoded:
    """Static facts of one instruction, cached by address."""

    address: int
    size: int
    name: str  # capstone's base name (no condition, no .w)
    text: str
    kind: str  # see _classify
    base: int  # cycles before refill/pipelining/wait states
    writes_pc: bool = False
    load_dest: int = -1  # destination register (0-15) of a single integer load
    addr_regs: frozenset[int] = frozenset()  # core registers (0-15) forming the address
    it_count: int = 0  # instructions governed, for IT
    div_regs: tuple[int, int] = (0, 0)  # core registers (dividend, divisor)
    known: bool = True


_CORE_NAMES = {f"r{i}": i for i in range(13)}
_CORE_NAMES.update({"sb": 9, "sl": 10, "fp": 11, "ip": 12, "sp": 13, "lr": 14, "pc": 15})


def _core(insn: Any, reg: int) -> int:
    """Core register number 0-15 of a capstone register id, or -1 (FP/none)."""
    return _CORE_NAMES.get(insn.reg_name(reg) or "", -1) if reg else -1


def _reg_count(insn: Any) -> int:
    """Registers in a register list, in 32-bit words (a D register counts 2)."""
    words = 0
    for op in insn.operands:
        if op.type == ARM_OP_REG:
            name = insn.reg_name(op.reg)
            words += 2 if name.startswith("d") else 1
    return words


class Decoder:
    """Capstone Thumb-2 (M-profile) decoder with the table above."""

    def __init__(self) -> None:
        self.cs = Cs(CS_ARCH_ARM, CS_MODE_THUMB | CS_MODE_MCLASS)
        self.cs.detail = True

    def decode(self, code: bytes, address: int) -> Decoded:
        insn = next(self.cs.disasm(code, address, 1), None)
        if insn is None:
            raise ValueError(f"cannot decode instruction at {address:#x}: {code.hex()}")
        return self._classify(insn)

    def _classify(self, insn: Any) -> Decoded:
        name = insn.insn_name()
        text = f"{insn.mnemonic} {insn.op_str}".strip()
        ops = insn.operands
        writes_pc = any(op.type == ARM_OP_REG and op.reg == ARM_REG_PC for op in ops[:1])
        common = {"address": insn.address, "size": insn.size, "name": name, "text": text}
        if name == "it":
            return Decoded(**common, kind="it", base=1, it_count=len(insn.mnemonic) - 1)
        if name in ALU_1:
            if writes_pc:
                return Decoded(**common, kind="pc_write", base=1, writes_pc=True)
            return Decoded(**common, kind="alu", base=1)
        if name in MUL_1:
            return Decoded(**common, kind="mul", base=1)
        if name in DIV:
            regs: tuple[int, int] | list[int]  # the register list below too
            regs = (_core(insn, ops[-2].reg), _core(insn, ops[-1].reg))
            return Decoded(**common, kind="div", base=2, div_regs=regs)
        if name in LOAD_1 or name in STORE_1:
            addr_regs = set()
            for op in ops:
                if op.type == ARM_OP_MEM:
                    addr_regs |= {_core(insn, r) for r in (op.mem.base, op.mem.index) if r}
            if name in LOAD_1 and writes_pc:
                return Decoded(**common, kind="load_pc", base=2, writes_pc=True)
            return Decoded(
                **common,
                kind="load" if name in LOAD_1 else "store",
                base=2,
                load_dest=_core(insn, ops[0].reg) if name in LOAD_1 else -1,
                addr_regs=frozenset(addr_regs),
            )
        if name in DUAL:
            return Decoded(**common, kind="dual", base=3)
        if name in MULTI:
            regs = [op.reg for op in ops if op.type == ARM_OP_REG]
            if name not in ("push", "pop"):
                regs = regs[1:]  # the base register
            loads_pc = name.startswith(("ldm", "pop")) and ARM_REG_PC in regs
            return Decoded(**common, kind="multi", base=1 + len(regs), writes_pc=loads_pc)
        if name in BRANCH_COND:
            return Decoded(**common, kind="branch", base=1)
        if name in BRANCH_ALWAYS:
            return Decoded(**common, kind="branch_always", base=1, writes_pc=True)
        if name in TABLE_BRANCH:
            return Decoded(**common, kind="branch_always", base=2, writes_pc=True)
        if name == "isb":
            return Decoded(**common, kind="branch_always", base=1, writes_pc=True)
        if name in MISC_1:
            return Decoded(**common, kind="misc", base=1)
        if name in FP_1:
            return Decoded(**common, kind="fp", base=1)
        if name == "vmov":
            # One core register <-> S register: 1; two core registers: 2.
            core = sum(1 for op in ops if op.type == ARM_OP_REG and _core(insn, op.reg) >= 0)
            return Decoded(**common, kind="fp", base=2 if core >= 2 else 1)
        if name in FP_MAC:
            return Decoded(**common, kind="fp", base=3)
        if name in FP_LONG:
            return Decoded(**common, kind="fp", base=FP_LONG[name])
        if name in FP_LDST:
            double = insn.reg_name(ops[0].reg).startswith("d")
            return Decoded(**common, kind="fp_mem", base=3 if double else 2)
        if name in FP_MULTI:
            words = _reg_count(insn)
            if name not in ("vpush", "vpop"):
                words -= 1  # the base register is a core register
            return Decoded(**common, kind="fp_mem", base=1 + words)
        return Decoded(**common, kind="unknown", base=1, known=False)


def div_cycles(dividend: int, divisor: int, signed: bool) -> int:
    """SDIV/UDIV estimate: the TRM's 2-12 cycles, terminating early by operand size.

    Modelled as 2 + ceil(quotient bits / 3), capped at 12; 2 when the quotient is 0 or
    the divisor is 0 (which returns 0 on the M4 with DIV_0_TRP clear).
    """
    if signed:
        dividend = abs(dividend - (1 << 32) if dividend & 0x8000_0000 else dividend)
        divisor = abs(divisor - (1 << 32) if divisor & 0x8000_0000 else divisor)
    if divisor == 0 or dividend < divisor:
        return 2
    quotient_bits = dividend.bit_length() - divisor.bit_length() + 1
    return min(12, 2 + math.ceil(quotient_bits / 3))


class LineCache:
    """Fully associative LRU cache of ``lines`` lines of ``line_bytes`` bytes."""

    def __init__(self, lines: int, line_bytes: int) -> None:
        self.lines = lines
        self.shift = line_bytes.bit_length() - 1
        self._tags: OrderedDict[int, None] = OrderedDict()
        self.misses = 0
        self.accesses = 0

    def access(self, address: int) -> bool:
        """True on a hit."""
        tag = address >> self.shift
        self.accesses += 1
        if tag in self._tags:
            self._tags.move_to_end(tag)
            return True
        self.misses += 1
        self._tags[tag] = None
        if len(self._tags) > self.lines:
            self._tags.popitem(last=False)
        return False

    def flush(self) -> None:
        self._tags.clear()


@dataclass
class FlashModel:
    """Crude STM32F4 flash + ART accelerator: every miss costs ``wait_states`` cycles."""

    wait_states: int = F405_WAIT_STATES
    icache_lines: int = 64
    dcache_lines: int = 8
    line_bytes: int = 16
    flash: tuple[int, int] = F405_FLASH

    def __post_init__(self) -> None:
        self.icache = LineCache(self.icache_lines, self.line_bytes)
        self.dcache = LineCache(self.dcache_lines, self.line_bytes)

    def in_flash(self, address: int) -> bool:
        return self.flash[0] <= address < self.flash[1]

    def fetch(self, address: int, size: int) -> int:
        """Wait cycles to fetch one instruction (one or two fetch lines)."""
        if not self.in_flash(address):
            return 0
        cycles = 0 if self.icache.access(address) else self.wait_states
        last = address + size - 1
        if last >> self.icache.shift != address >> self.icache.shift:
            cycles += 0 if self.icache.access(last) else self.wait_states
        return cycles

    def data_read(self, address: int) -> int:
        if not self.in_flash(address):
            return 0
        return 0 if self.dcache.access(address) else self.wait_states

    def flush(self) -> None:
        self.icache.flush()
        self.dcache.flush()


@dataclass
class CycleStats:
    instructions: int = 0  # issued, including IT-skipped ones
    cycles: int = 0  # zero wait states
    wait_cycles: int = 0  # flash wait states (0 without a FlashModel)
    skipped: int = 0  # instructions skipped by a failing IT condition
    taken_branches: int = 0
    refills: int = 0  # pipeline refills charged (cycles include refill * refills)
    refill: int = DEFAULT_REFILL
    unknown: Counter[str] = field(default_factory=Counter)
    by_kind: Counter[str] = field(default_factory=Counter)  # cycles per instruction kind
    by_function: Counter[str] = field(default_factory=Counter)  # cycles per function (profile)
    by_line: Counter[int] = field(default_factory=Counter)  # executions per 16-byte line (profile)

    def hot_bytes(self, share: float = 0.9) -> int:
        """Code bytes (16-byte lines, hottest first) that issue ``share`` of the
        instructions: compare with the 1 KB ART cache (profile runs only)."""
        total, covered, lines = sum(self.by_line.values()), 0, 0
        for _, n in self.by_line.most_common():
            if covered >= share * total:
                break
            covered += n
            lines += 1
        return 16 * lines

    @property
    def cycles_with_wait(self) -> int:
        return self.cycles + self.wait_cycles

    def cycles_at(self, refill: int) -> int:
        """Zero-wait cycles had P been ``refill`` (exact: refills are counted)."""
        return self.cycles + (refill - self.refill) * self.refills


class CycleModel:
    """Charges executed instructions in program order (see the module docstring).

    Call :meth:`execute` for each executed instruction before it runs (from the
    emulator's code hook, with ``regs`` reading core registers), :meth:`skip` for each
    instruction whose IT condition failed, :meth:`data_read` for each data read, and
    :meth:`finish` with the address control reached after the last instruction.
    """

    def __init__(
        self,
        refill: int = DEFAULT_REFILL,
        flash: FlashModel | None = None,
        where: Callable[[int], str] | None = None,
    ) -> None:
        self.refill = refill
        self.flash = flash
        self.where = where  # address -> function name, for a per-function profile
        self.stats = CycleStats(refill=refill)
        self._prev: Decoded | None = None
        self._prev_cycles = 0  # provisional cost of the previous instruction
        self._prev_was_load = False  # previous was a single integer LDR (pipelining)
        self._prev_load_dest = -1

    def execute(self, d: Decoded, regs: Callable[[int], int] | None = None) -> None:
        self._settle(d.address)
        cycles = d.base
        if d.kind in ("load", "store") and self._prev_was_load:
            if self._prev_load_dest not in d.addr_regs:
                cycles = 1  # address phase overlaps the previous load's data phase
        elif d.kind == "div" and regs is not None:
            cycles = div_cycles(regs(d.div_regs[0]), regs(d.div_regs[1]), d.name == "sdiv")
        if d.writes_pc and d.kind != "branch":
            cycles += self.refill  # always a pipeline refill
            self.stats.refills += 1
        self._prev_was_load = d.kind == "load"
        self._prev_load_dest = d.load_dest
        if not d.known:
            self.stats.unknown[d.name] += 1
        if self.where is not None:
            self.stats.by_line[d.address >> 4] += 1
        if self.flash is not None:
            self.stats.wait_cycles += self.flash.fetch(d.address, d.size)
        self._prev = d
        self._prev_cycles = cycles

    def skip(self, d: Decoded) -> None:
        """An instruction skipped by its IT condition: a 1-cycle NOP."""
        self._settle(d.address)
        self.stats.instructions += 1
        self.stats.skipped += 1
        self.stats.cycles += 1
        self.stats.by_kind["it_skipped"] += 1
        if self.where is not None:
            self.stats.by_function[self.where(d.address)] += 1
        if self.flash is not None:
            self.stats.wait_cycles += self.flash.fetch(d.address, d.size)
        self._prev_was_load = False

    def data_read(self, address: int) -> None:
        if self.flash is not None:
            self.stats.wait_cycles += self.flash.data_read(address)

    def finish(self, next_address: int) -> CycleStats:
        self._settle(next_address)
        return self.stats

    def _settle(self, next_address: int) -> None:
        """Charge the previous instruction now that the next address is known."""
        d = self._prev
        if d is None:
            return
        cycles = self._prev_cycles
        if next_address != d.address + d.size:
            if d.kind == "branch":
                cycles += self.refill
                self.stats.refills += 1
            if d.kind in ("branch", "branch_always") or d.writes_pc:
                self.stats.taken_branches += 1
        self.stats.instructions += 1
        self.stats.cycles += cycles
        self.stats.by_kind[d.kind] += cycles
        if self.where is not None:
            self.stats.by_function[self.where(d.address)] += cycles
        self._prev = None
