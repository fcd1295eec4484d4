"""Compare two checkpoints or model files tensor by tensor, bit for bit.

    python3 scripts/compare-weights.py A B

A and B are `.safetensors` or burnpack (`.bpk`, the optimizer state) files. Their bytes may
differ where the writers order a map differently; what must be equal is every tensor's name,
dtype, shape and data, and every scalar. Exits 1 on the first difference, naming it.
"""
import json
import struct
import sys


def cbor(data, i=0):
    """A minimal CBOR decoder (RFC 8949) for burnpack headers: returns (value, next index)."""
    head = data[i]
    major, info = head >> 5, head & 31
    i += 1
    if info < 24:
        arg = info
    elif info <= 27:
        size = 1 << (info - 24)
        arg = int.from_bytes(data[i:i + size], "big")
        i += size
    else:
        raise ValueError(f"unsupported CBOR item {head:#x} at byte {i - 1}")
    if major == 0:
        return arg, i
    if major == 1:
        return -1 - arg, i
    if major in (2, 3):
        raw = data[i:i + arg]
        return (bytes(raw) if major == 2 else raw.decode()), i + arg
    if major == 4:
        items = []
        for _ in range(arg):
            v, i = cbor(data, i)
            items.append(v)
        return items, i
    if major == 5:
        out = {}
        for _ in range(arg):
            k, i = cbor(data, i)
            v, i = cbor(data, i)
            out[k] = v
        return out, i
    if major == 6:
        return cbor(data, i)
    if major == 7:
        simple = {20: False, 21: True, 22: None}
        if info in simple:
            return simple[info], i
        if info == 26:
            return struct.unpack(">f", struct.pack(">I", arg))[0], i
        if info == 27:
            return struct.unpack(">d", struct.pack(">Q", arg))[0], i
    raise ValueError(f"unsupported CBOR item {head:#x}")


def tensors(path):
    """{name: (dtype, shape, bytes)} and the scalars of a safetensors or burnpack file."""
    data = open(path, "rb").read()
    if data[:4] == b"NRUB":
        n = struct.unpack("<I", data[6:10])[0]
        header, _ = cbor(data, 10)
        body = data[-(-(10 + n) // 256) * 256:]  # the data section starts 256-byte aligned
        scalars = header.get("scalars", {})
    else:
        n = struct.unpack("<Q", data[:8])[0]
        header = {"tensors": {k: v for k, v in json.loads(data[8:8 + n]).items() if k != "__metadata__"}}
        body = data[8 + n:]
        scalars = {}
    out = {}
    for name, t in header["tensors"].items():
        start, end = t["data_offsets"]
        out[name] = (t["dtype"], list(t["shape"]), body[start:end])
    return out, scalars


def main():
    a, b = sys.argv[1:3]
    (ta, sa), (tb, sb) = tensors(a), tensors(b)
    if sorted(ta) != sorted(tb):
        sys.exit(f"different tensors: {sorted(set(ta) ^ set(tb))[:5]}")
    for name in sorted(ta):
        if ta[name] != tb[name]:
            sys.exit(f"tensor {name} differs")
    if sa != sb:
        sys.exit(f"scalars differ: {[k for k in sa if sa.get(k) != sb.get(k)][:5]}")
    print(f"{len(ta)} tensors and {len(sa)} scalars equal")


main()
