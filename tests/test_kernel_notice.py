"""The first simulation says, in one line, that it compiles the kernel; later ones do not."""

from __future__ import annotations

import numpy as np

from magcarrier.control import kernel


class _FakeKernel:
    def __init__(self, signatures):
        self.signatures = signatures
        self.calls = 0

    def __call__(self, args, out):
        self.calls += 1


class _Args:
    start = np.zeros((2, 2))


def test_notice_before_a_compile(monkeypatch, capsys):
    fake = _FakeKernel([])
    monkeypatch.setattr(kernel, "_run_all", fake)
    monkeypatch.setattr(kernel, "machine_code_cached", lambda: False)
    out = kernel.run_batch(_Args())
    assert out.shape == (2, 3) and fake.calls == 1
    err = capsys.readouterr().err
    assert err == kernel.COMPILE_NOTICE + "\n"


def test_no_notice_when_cached_or_already_compiled(monkeypatch, capsys):
    monkeypatch.setattr(kernel, "_run_all", _FakeKernel([]))
    monkeypatch.setattr(kernel, "machine_code_cached", lambda: True)
    kernel.run_batch(_Args())
    monkeypatch.setattr(kernel, "_run_all", _FakeKernel(["compiled"]))
    monkeypatch.setattr(kernel, "machine_code_cached", lambda: False)
    kernel.run_batch(_Args())
    assert capsys.readouterr().err == ""


def test_cache_probe_answers_without_raising():
    assert isinstance(kernel.machine_code_cached(), bool)
