"""Emulated Cortex-M4 (unicorn) running the bare-metal ELF of ``firmware/m4``.

:class:`M4Emulator` loads the ELF into the STM32F405 memory map, writes inputs into the
bench buffers by symbol, calls a ``bench_*`` function (PC = symbol | 1, LR = a magic
return address it stops on) and reports instructions and estimated cycles from
:mod:`safeyaw.bench.timing`. Pitfalls handled here (DESIGN.md):

* ``UC_MODE_THUMB`` plus ``ctl_set_cpu_model(UC_CPU_ARM_CORTEX_M4)``; ``UC_MODE_MCLASS``
  silently gives a Cortex-M33. The FPU is enabled at reset in unicorn.
* unicorn 2.1.4 corrupts stores when a memory-read hook exists without a write hook, so
  a write hook is always installed with the read hook (it also tracks stack depth).
* Instructions whose IT condition fails fire no code hook: after each IT instruction
  the model expects the governed instructions and charges the missing ones as skipped.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from elftools.elf.constants import SH_FLAGS
from elftools.elf.elffile import ELFFile
from elftools.elf.sections import SymbolTableSection

# mypy reads unicorn's Python 2 module, which does not re-export Uc and UcError.
from unicorn import (  # type: ignore[attr-defined]
    UC_ARCH_ARM,
    UC_HOOK_CODE,
    UC_HOOK_MEM_READ,
    UC_HOOK_MEM_WRITE,
    UC_MODE_THUMB,
    Uc,
    UcError,
)
from unicorn.arm_const import (
    UC_ARM_REG_LR,
    UC_ARM_REG_PC,
    UC_ARM_REG_R0,
    UC_ARM_REG_S0,
    UC_ARM_REG_SP,
    UC_CPU_ARM_CORTEX_M4,
)

from safeyaw.bench.timing import (
    DEFAULT_REFILL,
    CycleModel,
    CycleStats,
    Decoded,
    Decoder,
    FlashModel,
)

ELF_IN_REPO = Path("firmware") / "m4" / "build" / "safeyaw_m4.elf"


def default_elf() -> Path:
    """$SAFEYAW_M4_ELF, else the build of the source tree this module lives in (editable
    or PYTHONPATH use), else ``firmware/m4/build/safeyaw_m4.elf`` under the current
    directory (an installed package run from the repository, as ``make bench`` does)."""
    if os.environ.get("SAFEYAW_M4_ELF"):
        return Path(os.environ["SAFEYAW_M4_ELF"])
    source_tree = Path(__file__).resolve().parents[3] / ELF_IN_REPO
    return source_tree if source_tree.exists() else Path.cwd() / ELF_IN_REPO


#: STM32F405 regions: name -> (base, size).
MEMORY = {
    "flash": (0x0800_0000, 0x10_0000),
    "sram": (0x2000_0000, 0x2_0000),
    "ccm": (0x1000_0000, 0x1_0000),
}
#: Return address of every call: a page outside the F405 map, holding ``b .``.
MAGIC_RETURN = 0x0000_1000
MAX_INSTRUCTIONS = 50_000_000

_CORE_REGS = [UC_ARM_REG_R0 + i for i in range(13)] + [UC_ARM_REG_SP, UC_ARM_REG_LR, UC_ARM_REG_PC]


def check_same_as_plain(counted: object, plain: object, case: object) -> None:
    """The counting hooks must not change what the emulated code computes: unicorn's
    memory hooks have been seen to break predicated (IT-block) loads and stores. A counted
    run whose outputs differ from a run without hooks measured another execution."""
    if counted != plain:
        raise RuntimeError(
            f"the counted emulation diverged from the run without hooks ({counted} != "
            f"{plain}) for {case}: its cycle figures would be of another execution"
        )


@dataclass
class RunResult:
    """One emulated call. ``stats.cycles`` is the zero-wait estimate; with the flash model
    on, ``stats.wait_cycles`` holds the extra flash wait states of the same run."""

    symbol: str
    stats: CycleStats
    flash: bool = False
    stack_bytes: int = 0  # deepest stack use seen (bytes below the initial SP)
    r0: int = 0

    @property
    def instructions(self) -> int:
        return self.stats.instructions

    @property
    def cycles(self) -> int:
        return self.stats.cycles

    @property
    def cycles_wait(self) -> int | None:
        """Cycles with 5 flash wait states and the crude ART cache (``flash=True``)."""
        return self.stats.cycles_with_wait if self.flash else None


@dataclass
class _Trace:
    model: CycleModel
    pending_it: list[int] = field(default_factory=list)  # addresses governed by an IT


class M4Emulator:
    """A Cortex-M4 running one ELF (or raw Thumb code) in the STM32F405 memory map."""

    def __init__(self, elf: str | os.PathLike[str] | None = None, *, code: bytes | None = None):
        self.symbols: dict[str, tuple[int, int]] = {}
        self._images: list[tuple[int, bytes]] = []
        self._zero: list[tuple[int, int]] = []
        if code is not None:
            self._images.append((MEMORY["flash"][0], code))
            self.symbols["_start"] = (MEMORY["flash"][0], len(code))
            self.initial_sp = MEMORY["sram"][0] + MEMORY["sram"][1]
            self.stack_region = (self.initial_sp - 0x4000, self.initial_sp)
        else:
            self._load_elf(Path(elf) if elf else default_elf())
        self.decoder = Decoder()
        self._decoded: dict[int, Decoded] = {}
        self._where: dict[int, str] = {}
        self._hook_set: tuple[bool, bool] | None = None
        self._functions: list[tuple[int, int, str]] | None = None
        # unicorn's Uc is untyped (mypy reads its Python 2 module): Any.
        self.uc: Any = cast(Any, Uc(UC_ARCH_ARM, UC_MODE_THUMB))  # type: ignore[no-untyped-call]
        self.uc.ctl_set_cpu_model(UC_CPU_ARM_CORTEX_M4)
        for base, size in MEMORY.values():
            self.uc.mem_map(base, size)
        self.uc.mem_map(MAGIC_RETURN, 0x1000)
        self.uc.mem_write(MAGIC_RETURN, b"\xfe\xe7")  # b .
        self.reset()

    # --- loading -----------------------------------------------------------------------

    def _load_elf(self, path: Path) -> None:
        if not path.exists():
            raise FileNotFoundError(f"{path} not found: run `make m4` first")
        with path.open("rb") as fh:
            elf = ELFFile(fh)
            if elf["e_machine"] != "EM_ARM":
                raise ValueError(f"{path} is not an ARM ELF")
            for sec in elf.iter_sections():
                if not sec["sh_flags"] & SH_FLAGS.SHF_ALLOC or sec["sh_size"] == 0:
                    continue
                if sec["sh_type"] == "SHT_NOBITS":
                    self._zero.append((sec["sh_addr"], sec["sh_size"]))
                else:
                    self._images.append((sec["sh_addr"], sec.data()))
            for seg in elf.iter_segments():
                # Load images of sections that run elsewhere (.data: its flash copy).
                if seg["p_type"] == "PT_LOAD" and seg["p_paddr"] != seg["p_vaddr"]:
                    self._images.append((seg["p_paddr"], seg.data()))
            for sec in elf.iter_sections():
                if isinstance(sec, SymbolTableSection):
                    for sym in sec.iter_symbols():
                        kind = sym["st_info"]["type"]
                        if not sym.name or sym.name.startswith("$"):
                            continue  # mapping symbols ($t, $d)
                        if kind == "STT_FUNC":  # Thumb bit cleared: addresses are even
                            self.symbols[sym.name] = (sym["st_value"] & ~1, sym["st_size"])
                        elif kind in ("STT_OBJECT", "STT_NOTYPE"):
                            self.symbols.setdefault(sym.name, (sym["st_value"], sym["st_size"]))
        self.initial_sp = self.symbols["_estack"][0]
        self.stack_region = (self.symbols["_sstack"][0], self.initial_sp)

    def reset(self) -> None:
        """Rewrite .text/.data images and zero .bss (fresh state, as after Reset_Handler)."""
        for addr, data in self._images:
            self.uc.mem_write(addr, bytes(data))
        for addr, size in self._zero:
            self.uc.mem_write(addr, b"\0" * size)

    # --- memory helpers ------------------------------------------------------------------

    def address(self, symbol: str) -> int:
        try:
            return self.symbols[symbol][0]
        except KeyError:
            raise KeyError(f"symbol {symbol!r} not in the ELF") from None

    def write(self, symbol: str, data: bytes, offset: int = 0) -> None:
        addr, size = self.symbols[symbol]
        if size and offset + len(data) > size:
            raise ValueError(f"{len(data)} bytes at +{offset} overflow {symbol} ({size} B)")
        self.uc.mem_write(addr + offset, data)

    def read(self, symbol: str, size: int | None = None, offset: int = 0) -> bytes:
        addr, sym_size = self.symbols[symbol]
        return bytes(self.uc.mem_read(addr + offset, sym_size if size is None else size))

    def function_at(self, address: int) -> str:
        """Name of the function holding ``address`` (for profiles)."""
        name = self._where.get(address)
        if name is None:
            if self._functions is None:
                funcs = [
                    (a, a + s, n)
                    for n, (a, s) in self.symbols.items()
                    if s and MEMORY["flash"][0] <= a < MEMORY["flash"][0] + MEMORY["flash"][1]
                ]
                self._functions = sorted(funcs)
            name = next((n for lo, hi, n in self._functions if lo <= address < hi), "?")
            self._where[address] = name
        return name

    def core_reg(self, n: int) -> int:
        """Core register r<n> (13 = SP, 14 = LR, 15 = PC)."""
        return cast(int, self.uc.reg_read(_CORE_REGS[n]))

    def fp_reg(self, n: int) -> float:
        """Single-precision register s<n> as a float."""
        bits = self.uc.reg_read(UC_ARM_REG_S0 + n)
        return cast(float, struct.unpack("<f", struct.pack("<I", bits & 0xFFFF_FFFF))[0])

    # --- running ---------------------------------------------------------------------------

    def call(
        self,
        symbol: str,
        *,
        count: bool = True,
        flash: bool | FlashModel = False,
        refill: int = DEFAULT_REFILL,
        args: tuple[int, ...] = (),
        profile: bool = False,
    ) -> RunResult:
        """Call ``symbol`` (a function in the image) and return at ``MAGIC_RETURN``.

        ``count=False`` runs without hooks (fast, no cycle figures). ``flash=True`` counts
        the flash wait states too, from cold caches; pass a :class:`FlashModel` instead to
        keep its cache state across calls (warm). ``profile=True`` fills ``stats.by_function``
        (cycles per function, callees excluded).
        """
        start = self.address(symbol)
        # unicorn instruments code for hooks when it translates it: blocks cached by a
        # run with other hooks would run uninstrumented, so flush when the set changes.
        flash_model = flash if isinstance(flash, FlashModel) else FlashModel() if flash else None
        flash = flash_model is not None
        hook_set = (count, flash and count)
        if hook_set != self._hook_set or count:
            self.uc.ctl_flush_tb()
            self._hook_set = hook_set
        for i, value in enumerate(args[:4]):
            self.uc.reg_write(UC_ARM_REG_R0 + i, value)
        self.uc.reg_write(UC_ARM_REG_SP, self.initial_sp)
        self.uc.reg_write(UC_ARM_REG_LR, MAGIC_RETURN | 1)
        model = CycleModel(refill, flash_model, self.function_at if profile else None)
        hooks: list[int] = []
        low_sp = [self.initial_sp, *self.stack_region]
        if count:
            trace = _Trace(model)
            hooks.append(self.uc.hook_add(UC_HOOK_CODE, self._on_code, trace))
            if flash:
                lo, size = MEMORY["flash"]
                hooks.append(
                    self.uc.hook_add(UC_HOOK_MEM_READ, self._on_read, model, lo, lo + size - 1)
                )
            # Always paired with the read hook (unicorn 2.1.4 pitfall); tracks the stack.
            hooks.append(self.uc.hook_add(UC_HOOK_MEM_WRITE, self._on_write, low_sp))
        try:
            self.uc.emu_start(start | 1, MAGIC_RETURN, count=MAX_INSTRUCTIONS)
        except UcError as exc:
            pc = self.uc.reg_read(UC_ARM_REG_PC)
            raise RuntimeError(f"emulation of {symbol} failed at pc={pc:#x}: {exc}") from exc
        finally:
            for h in hooks:
                self.uc.hook_del(h)
        pc = self.uc.reg_read(UC_ARM_REG_PC)
        if pc != MAGIC_RETURN:
            raise RuntimeError(f"{symbol} did not return (pc={pc:#x} after the limit)")
        if count:
            self._drain_it(trace, MAGIC_RETURN)
        return RunResult(
            symbol,
            model.finish(MAGIC_RETURN),
            flash,
            self.initial_sp - low_sp[0],
            self.uc.reg_read(UC_ARM_REG_R0),
        )

    def _decode(self, address: int) -> Decoded:
        d = self._decoded.get(address)
        if d is None:
            d = self.decoder.decode(bytes(self.uc.mem_read(address, 4)), address)
            self._decoded[address] = d
        return d

    def _drain_it(self, trace: _Trace, address: int) -> None:
        """Charge IT-governed instructions that did not fire a hook before ``address``."""
        while trace.pending_it and trace.pending_it[0] != address:
            trace.model.skip(self._decode(trace.pending_it.pop(0)))
        if trace.pending_it:
            trace.pending_it.pop(0)

    def _on_code(self, uc: Any, address: int, size: int, trace: _Trace) -> None:
        if trace.pending_it:
            self._drain_it(trace, address)
        d = self._decoded.get(address) or self._decode(address)
        if d.kind == "div":
            trace.model.execute(d, lambda n: uc.reg_read(_CORE_REGS[n]))
        else:
            trace.model.execute(d)
        if d.kind == "it":
            nxt, block = address + d.size, []
            for _ in range(d.it_count):
                block.append(nxt)
                nxt += self._decode(nxt).size
            trace.pending_it = block

    @staticmethod
    def _on_read(
        uc: Any, access: int, address: int, size: int, value: int, model: CycleModel
    ) -> None:
        model.data_read(address)

    @staticmethod
    def _on_write(
        uc: Any, access: int, address: int, size: int, value: int, track: list[int]
    ) -> None:
        # track = [deepest address written, stack bottom, stack top]
        if track[1] <= address < track[0]:
            track[0] = address


# --- assembling test snippets ---------------------------------------------------------------


def toolchain_available() -> bool:
    return shutil.which("arm-none-eabi-as") is not None


def assemble(source: str) -> bytes:
    """Assemble Thumb-2 source (unified syntax, Cortex-M4F) into raw code at offset 0."""
    head = ".syntax unified\n.thumb\n.text\n.global _start\n.thumb_func\n_start:\n"
    with tempfile.TemporaryDirectory() as tmp:
        src, obj, raw = (Path(tmp) / n for n in ("s.s", "s.o", "s.bin"))
        src.write_text(head + source + "\n")
        flags = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
        subprocess.run(["arm-none-eabi-as", *flags, str(src), "-o", str(obj)], check=True)
        subprocess.run(
            ["arm-none-eabi-objcopy", "-O", "binary", "-j", ".text", str(obj), str(raw)],
            check=True,
        )
        return raw.read_bytes()


def f32(*values: float) -> bytes:
    return struct.pack(f"<{len(values)}f", *values)
