"""Prints the golden CDR bytes of msgs/tests/golden_cdr.rs: `key hex` per sample.

Run from the repository root with the test venv: `.venv/bin/python tests/interop/make_golden_cdr.py`.
"""
from samples import samples, typestore

ts = typestore()
for key, (typename, msg) in samples(ts).items():
    print(key, ts.serialize_cdr(msg, typename).hex())
