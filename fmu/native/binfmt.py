"""What a shared library needs and offers, read from the file itself (ELF, PE, Mach-O), and universal Mach-O.

The portable-binary checks of the native FMUs (:mod:`fogcompass.fmu.native.platforms`) and their
tests read the binaries with these functions instead of trusting the compiler: which libraries an
ELF shared object needs and which glibc symbol versions (``.gnu.version_r``), which DLLs a PE
image imports, and what each slice of a (universal) Mach-O dylib declares -- architecture,
minimum macOS, install name, linked dylibs, code signature.  Each reader returns the exported
function names too.  :func:`write_universal` joins thin Mach-O files into one universal ("fat")
file, which is what ``lipo -create`` makes.

The layouts are those of the public format specifications: the System V ABI / ELF-64 and the
GNU symbol-versioning sections, the Microsoft PE/COFF specification (PE32+), and Apple's
``<mach-o/loader.h>`` / ``<mach-o/fat.h>``.  Only what the checks need is read; a malformed
file raises :class:`BinaryFormatError` naming the file and what is wrong.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["BinaryFormatError", "ElfInfo", "PeInfo", "MachOSlice", "read_elf", "read_pe", "read_macho",
           "write_universal", "glibc_version", "CPU_NAMES"]


class BinaryFormatError(ValueError):
    """The file is not the binary format expected, or is truncated/corrupt; the message says which."""


def _data(path) -> bytes:
    return Path(path).read_bytes()


def _cstr(buf: bytes, off: int, what: str, path) -> str:
    end = buf.find(b"\0", off)
    if off < 0 or off >= len(buf) or end < 0:
        raise BinaryFormatError(f"{path}: {what} string offset {off} is outside the file")
    return buf[off:end].decode("utf-8", "replace")


def _unpack(fmt: str, buf: bytes, off: int, path, what: str):
    size = struct.calcsize(fmt)
    if off < 0 or off + size > len(buf):
        raise BinaryFormatError(f"{path}: truncated {what} at byte {off}")
    return struct.unpack_from(fmt, buf, off)


# --- ELF --------------------------------------------------------------------------------------------
@dataclass
class ElfInfo:
    """An ELF-64 shared object: machine, DT_NEEDED libraries, needed symbol versions, exported functions."""

    machine: int
    needed: list[str]
    #: library -> symbol-version names needed from it (e.g. ``{"libm.so.6": ["GLIBC_2.2.5"]}``)
    version_needs: dict[str, list[str]]
    exports: list[str]

    @property
    def max_glibc(self) -> tuple[int, ...]:
        """The newest ``GLIBC_x.y[.z]`` version needed, as a tuple (``()`` if none)."""
        versions = [glibc_version(v) for vs in self.version_needs.values() for v in vs]
        return max((v for v in versions if v), default=())


def glibc_version(name: str) -> tuple[int, ...] | None:
    """``"GLIBC_2.17"`` -> ``(2, 17)``; None for another version name (``GLIBC_PRIVATE``, ``GCC_3.0``)."""
    if not name.startswith("GLIBC_"):
        return None
    try:
        return tuple(int(p) for p in name[6:].split("."))
    except ValueError:
        return None


EM_X86_64 = 62
_SHT_DYNSYM, _SHT_DYNAMIC, _SHT_VERNEED = 11, 6, 0x6FFFFFFE
_DT_NEEDED = 1


def read_elf(path) -> ElfInfo:
    """Read an ELF-64 little-endian shared object (the linux64 FMU binaries)."""
    b = _data(path)
    if b[:4] != b"\x7fELF":
        raise BinaryFormatError(f"{path}: not an ELF file")
    if b[4] != 2 or b[5] != 1:
        raise BinaryFormatError(f"{path}: not a 64-bit little-endian ELF file (class {b[4]}, data {b[5]})")
    (e_type, e_machine, _v, _entry, _phoff, e_shoff, _flags, _ehsize, _phentsize, _phnum, e_shentsize, e_shnum,
     _shstrndx) = _unpack("<HHIQQQIHHHHHH", b, 16, path, "ELF header")
    if e_shoff == 0 or e_shnum == 0:
        raise BinaryFormatError(f"{path}: ELF file without section headers")
    sections = []
    for i in range(e_shnum):
        (_name, sh_type, _fl, _addr, sh_offset, sh_size, sh_link, sh_info, _align,
         sh_entsize) = _unpack("<IIQQQQIIQQ", b, e_shoff + i * e_shentsize, path, "section header")
        sections.append((sh_type, sh_offset, sh_size, sh_link, sh_info, sh_entsize))

    def strtab(idx):
        if not 0 <= idx < len(sections):
            raise BinaryFormatError(f"{path}: section link {idx} out of range")
        return sections[idx][1]

    needed, version_needs, exports = [], {}, []
    for sh_type, off, size, link, info, entsize in sections:
        if sh_type == _SHT_DYNAMIC:
            base = strtab(link)
            for k in range(size // 16):
                tag, val = _unpack("<qQ", b, off + 16 * k, path, "dynamic entry")
                if tag == 0:
                    break
                if tag == _DT_NEEDED:
                    needed.append(_cstr(b, base + val, "DT_NEEDED", path))
        elif sh_type == _SHT_VERNEED:
            base = strtab(link)
            pos = off
            for _ in range(info):  # sh_info = number of Verneed entries
                _ver, cnt, vn_file, vn_aux, vn_next = _unpack("<HHIII", b, pos, path, "Verneed")
                lib = _cstr(b, base + vn_file, "Verneed file", path)
                apos = pos + vn_aux
                for _ in range(cnt):
                    _hash, _flags, _other, vna_name, vna_next = _unpack("<IHHII", b, apos, path, "Vernaux")
                    version_needs.setdefault(lib, []).append(_cstr(b, base + vna_name, "Vernaux name", path))
                    if vna_next == 0:
                        break
                    apos += vna_next
                if vn_next == 0:
                    break
                pos += vn_next
        elif sh_type == _SHT_DYNSYM:
            base = strtab(link)
            for k in range(size // max(entsize, 24)):
                st_name, st_info, st_other, st_shndx, _value, _size = _unpack("<IBBHQQ", b, off + 24 * k, path,
                                                                              "dynamic symbol")
                bind, typ, vis = st_info >> 4, st_info & 0xF, st_other & 3
                if st_shndx != 0 and bind in (1, 2) and typ == 2 and vis == 0:  # defined global FUNC, default
                    exports.append(_cstr(b, base + st_name, "symbol name", path))
    if e_type != 3:  # ET_DYN
        raise BinaryFormatError(f"{path}: ELF type {e_type} is not a shared object (3)")
    return ElfInfo(machine=e_machine, needed=needed, version_needs=version_needs, exports=sorted(exports))


# --- PE ---------------------------------------------------------------------------------------------
@dataclass
class PeInfo:
    """A PE32+ image: machine, whether it is a DLL, the imported DLLs and the exported names."""

    machine: int
    is_dll: bool
    imports: list[str]
    exports: list[str]


IMAGE_FILE_MACHINE_AMD64 = 0x8664


def read_pe(path) -> PeInfo:
    """Read a PE32+ (64-bit Windows) image's import and export tables (the win64 FMU binaries)."""
    b = _data(path)
    if b[:2] != b"MZ":
        raise BinaryFormatError(f"{path}: not a PE file (no MZ header)")
    (pe,) = _unpack("<I", b, 0x3C, path, "DOS header")
    if b[pe:pe + 4] != b"PE\0\0":
        raise BinaryFormatError(f"{path}: no PE signature at byte {pe}")
    machine, nsec, _ts, _sym, _nsym, opt_size, chars = _unpack("<HHIIIHH", b, pe + 4, path, "COFF header")
    opt = pe + 24
    (magic,) = _unpack("<H", b, opt, path, "optional header")
    if magic != 0x20B:
        raise BinaryFormatError(f"{path}: optional header magic {magic:#x} is not PE32+ (0x20b)")
    (ndirs,) = _unpack("<I", b, opt + 108, path, "optional header")
    dirs = [_unpack("<II", b, opt + 112 + 8 * i, path, "data directory") for i in range(min(ndirs, 16))]
    sec = opt + opt_size
    sections = []
    for i in range(nsec):
        _name, vsize, vaddr, raw_size, raw_ptr = _unpack("<8sIIII", b, sec + 40 * i, path, "section header")
        sections.append((vaddr, max(vsize, raw_size), raw_ptr))

    def at(rva):
        for vaddr, size, raw in sections:
            if vaddr <= rva < vaddr + size:
                return raw + rva - vaddr
        raise BinaryFormatError(f"{path}: RVA {rva:#x} is in no section")

    imports = []
    if len(dirs) > 1 and dirs[1][0]:
        pos = at(dirs[1][0])
        while True:
            _oft, _ts2, _fwd, name_rva, first_thunk = _unpack("<IIIII", b, pos, path, "import descriptor")
            if name_rva == 0 and first_thunk == 0:
                break
            imports.append(_cstr(b, at(name_rva), "import name", path))
            pos += 20
    exports = []
    if dirs and dirs[0][0]:
        e = at(dirs[0][0])
        (_f, _ts3, _maj, _min, _name, _base, _nfun, nnames, _afun, anames,
         _aord) = _unpack("<IIHHIIIIIII", b, e, path, "export directory")
        names_at = at(anames) if nnames else 0
        for i in range(nnames):
            (rva,) = _unpack("<I", b, names_at + 4 * i, path, "export name pointer")
            exports.append(_cstr(b, at(rva), "export name", path))
    return PeInfo(machine=machine, is_dll=bool(chars & 0x2000), imports=imports, exports=sorted(exports))


# --- Mach-O -----------------------------------------------------------------------------------------
CPU_TYPE_X86_64, CPU_TYPE_ARM64 = 0x01000007, 0x0100000C
CPU_NAMES = {CPU_TYPE_X86_64: "x86_64", CPU_TYPE_ARM64: "arm64"}
_MH_MAGIC_64, _FAT_MAGIC = 0xFEEDFACF, 0xCAFEBABE
_LC_LOAD_DYLIB, _LC_ID_DYLIB, _LC_SYMTAB, _LC_CODE_SIGNATURE = 0xC, 0xD, 0x2, 0x1D
_LC_VERSION_MIN_MACOSX, _LC_BUILD_VERSION, _LC_LOAD_WEAK_DYLIB, _LC_REEXPORT_DYLIB = 0x24, 0x32, 0x80000018, 0x8000001F
_MH_DYLIB = 6


@dataclass
class MachOSlice:
    """One architecture of a Mach-O file."""

    arch: str
    cputype: int
    cpusubtype: int
    filetype: int
    #: LC_ID_DYLIB name (the install name), None if the file has none
    install_name: str | None
    #: minimum macOS version (LC_BUILD_VERSION or LC_VERSION_MIN_MACOSX), e.g. (10, 13, 0)
    min_macos: tuple[int, int, int] | None
    dylibs: list[str]
    code_signature: bool
    exports: list[str] = field(default_factory=list)
    offset: int = 0
    size: int = 0


def _version(v: int) -> tuple[int, int, int]:
    return (v >> 16, (v >> 8) & 0xFF, v & 0xFF)


def _read_thin(b: bytes, base: int, size: int, path) -> MachOSlice:
    (magic,) = _unpack("<I", b, base, path, "Mach-O header")
    if magic != _MH_MAGIC_64:
        raise BinaryFormatError(f"{path}: slice at byte {base} is not a 64-bit little-endian Mach-O (magic {magic:#x})")
    _m, cputype, cpusubtype, filetype, ncmds, _sizeofcmds, _flags, _res = _unpack("<IiiIIIII", b, base, path,
                                                                                 "Mach-O header")
    pos = base + 32
    install_name, min_macos, dylibs, signed, exports = None, None, [], False, []
    for _ in range(ncmds):
        cmd, cmdsize = _unpack("<II", b, pos, path, "load command")
        if cmdsize < 8:
            raise BinaryFormatError(f"{path}: load command {cmd:#x} has size {cmdsize}")
        if cmd in (_LC_ID_DYLIB, _LC_LOAD_DYLIB, _LC_LOAD_WEAK_DYLIB, _LC_REEXPORT_DYLIB):
            (name_off,) = _unpack("<I", b, pos + 8, path, "dylib command")
            name = _cstr(b, pos + name_off, "dylib name", path)
            if cmd == _LC_ID_DYLIB:
                install_name = name
            else:
                dylibs.append(name)
        elif cmd == _LC_BUILD_VERSION:
            _platform, minos = _unpack("<II", b, pos + 8, path, "build version")
            min_macos = _version(minos)
        elif cmd == _LC_VERSION_MIN_MACOSX and min_macos is None:
            (ver,) = _unpack("<I", b, pos + 8, path, "version min")
            min_macos = _version(ver)
        elif cmd == _LC_CODE_SIGNATURE:
            signed = True
        elif cmd == _LC_SYMTAB:
            symoff, nsyms, stroff, _strsize = _unpack("<IIII", b, pos + 8, path, "symtab")
            for k in range(nsyms):
                n_strx, n_type, _sect, _desc, _value = _unpack("<IBBHQ", b, base + symoff + 16 * k, path, "nlist")
                if n_type & 0x01 and (n_type & 0x0E) == 0x0E and not n_type & 0xE0:  # N_EXT, N_SECT, not stab
                    exports.append(_cstr(b, base + stroff + n_strx, "symbol name", path))
        pos += cmdsize
    return MachOSlice(arch=CPU_NAMES.get(cputype, f"cpu{cputype:#x}"), cputype=cputype, cpusubtype=cpusubtype,
                      filetype=filetype, install_name=install_name, min_macos=min_macos, dylibs=dylibs,
                      code_signature=signed, exports=sorted(exports), offset=base, size=size)


def read_macho(path) -> list[MachOSlice]:
    """The slices of a thin or universal Mach-O file (one per architecture)."""
    b = _data(path)
    (magic_be,) = _unpack(">I", b, 0, path, "header")
    if magic_be == _FAT_MAGIC:
        (n,) = _unpack(">I", b, 4, path, "fat header")
        if not 0 < n <= 16:
            raise BinaryFormatError(f"{path}: universal header claims {n} architectures")
        slices = []
        for i in range(n):
            _cpu, _sub, off, size, _align = _unpack(">iiIII", b, 8 + 20 * i, path, "fat_arch")
            if off + size > len(b):
                raise BinaryFormatError(f"{path}: slice {i} ({off}+{size} bytes) runs past the end of the file")
            slices.append(_read_thin(b, off, size, path))
        return slices
    return [_read_thin(b, 0, len(b), path)]


def write_universal(thin_paths, out) -> Path:
    """Join thin Mach-O files (one per architecture) into the universal file ``out``; returns ``out``.

    Each slice starts on a 2**14-byte boundary (the arm64 page size; also valid for x86_64).
    """
    align = 14
    slices = []
    for p in thin_paths:
        b = _data(p)
        if b[:4] == struct.pack(">I", _FAT_MAGIC):
            raise BinaryFormatError(f"{p}: already a universal file")
        (s,) = read_macho(p)
        slices.append((s, b))
    if len({s.cputype for s, _ in slices}) != len(slices):
        raise BinaryFormatError("two slices of the same architecture: " + ", ".join(s.arch for s, _ in slices))
    header = struct.pack(">II", _FAT_MAGIC, len(slices))
    offset = len(header) + 20 * len(slices)
    body, arch_entries = [], []
    for s, b in slices:
        offset = -(-offset // (1 << align)) * (1 << align)
        arch_entries.append(struct.pack(">iiIII", s.cputype, s.cpusubtype, offset, len(b), align))
        body.append((offset, b))
        offset += len(b)
    out = Path(out)
    buf = bytearray(offset)
    head = header + b"".join(arch_entries)
    buf[:len(head)] = head
    for off, b in body:
        buf[off:off + len(b)] = b
    out.write_bytes(bytes(buf))
    return out
