"""The documentation site (``make docs``), built here and opened page by page in a browser.

The build is ``sphinx-build -W --keep-going`` into a temporary folder: any warning fails it.
After a clean ``make docs`` (``build/docs/complete``) it starts from a copy of that build's
doctrees, so only what changed since is read again (every page is still written, its links
resolved anew); otherwise it builds from nothing. Headless Chromium (the Debian
``chromium``, driven by Playwright without a browser download, as in
``tests/test_live_view.py``) then opens every page and fails on a console error, an image
that does not load, or an internal link whose page or anchor does not exist; the landing
page's claims table must hold the numbers of ``figures/claims.csv`` and of the report's
claims table. The tests skip, saying why, where the docs extra, Playwright or Chromium is
not installed, or where ``make figures`` has not written ``figures/claims.csv``.
"""

from __future__ import annotations

import functools
import html
import importlib.util
import inspect
import re
import shutil
import subprocess
import sys
import time
import zlib
from pathlib import Path
from types import SimpleNamespace
from urllib.parse import unquote, urlsplit

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
FIGURES = ROOT / "figures"
BUILT = ROOT / "build" / "docs"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DOCS_EXTRA = ("sphinx", "myst_nb", "numpydoc", "furo", "sphinxarg", "latex2mathml")
MISSING = [m for m in DOCS_EXTRA if importlib.util.find_spec(m) is None]
CLAIM_COLUMNS = ("item", "statement", "paper", "ours", "unit", "status", "evidence", "basis")
"""The ledger's columns in the order of the claims table (report and landing page)."""

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.skipif(
        bool(MISSING),
        reason=f"the docs extra is not installed ({', '.join(MISSING)}): make docs installs it",
    ),
]
needs_browser = pytest.mark.skipif(
    CHROMIUM is None or importlib.util.find_spec("playwright") is None,
    reason="Debian chromium (make apt-deps) or playwright (the test extra) is not installed",
)


def _sphinx(out: Path, *extra: str) -> subprocess.CompletedProcess:
    # two processes read and write the pages, as make docs builds them
    cmd = [sys.executable, "-m", "sphinx", "-j", "2", "-W", "--keep-going", "-q", "-b", "html"]
    cmd += ["-d", str(out / "doctrees"), *extra, str(DOCS), str(out / "html")]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The built site's folder (``…/html``)."""
    if not (FIGURES / "claims.csv").is_file():
        pytest.skip("figures/claims.csv is missing: run make figures first")
    out = tmp_path_factory.mktemp("docs")
    extra = []
    if (BUILT / "complete").is_file():  # a clean make docs: start from what it read
        shutil.copytree(BUILT / "doctrees", out / "doctrees")
        # every page written again, so each link is resolved against the objects as they are
        # now (a page left unchanged keeps links into pages that changed)
        extra = ["-a"]
    t0 = time.perf_counter()
    res = _sphinx(out, *extra)
    assert res.returncode == 0, f"sphinx-build failed:\n{res.stdout}\n{res.stderr}"
    assert "WARNING" not in res.stderr, res.stderr
    print(f"site built in {time.perf_counter() - t0:.1f} s")
    return out / "html"


# -- the checker ---------------------------------------------------------------------------


_ID = re.compile(r"""<[^>]*?\sid=["']([^"']+)["']|<a\s[^>]*?\bname=["']([^"']+)["']""")
"""An ``id`` of any element or the ``name`` of an ``<a>``: the fragments a link may point to."""


def _anchors(page: Path, cache: dict[Path, set[str]]) -> set[str]:
    if page not in cache:
        text = page.read_text(encoding="utf-8", errors="replace")
        cache[page] = {html.unescape(i or n) for i, n in _ID.findall(text)}
    return cache[page]


_IMAGES_JS = """async () => {
    const imgs = Array.from(document.images);
    await Promise.all(imgs.map(i => i.decode().catch(() => null)));
    return imgs.filter(i => i.naturalWidth === 0).map(i => i.getAttribute('src'));
}"""
_LINKS_JS = "() => Array.from(document.querySelectorAll('a[href]'), a => a.href)"


def check_pages(tabs, root: Path, pages: list[Path]) -> list[str]:
    """Open each page in the browser; return every problem found, one line each.

    Parameters
    ----------
    tabs : playwright.sync_api.Page or list of them
        Browser tabs; with several, as many pages load at once (each tab's problems are
        its own page's).
    root : Path
        The site's folder: a ``file://`` link outside it is an error, one inside it must
        name an existing file and, with a fragment, an anchor of that file.
    pages : list of Path
        The HTML files to open.

    Returns
    -------
    list of str
        ``"<page>: <what>"`` per console error, uncaught exception, failed request, image
        with ``naturalWidth`` 0 and unresolved internal link, in the order of ``pages``
        and sorted within a page (the browser reports its events in no fixed order).
    """
    root = root.resolve()
    tabs = tabs if isinstance(tabs, list) else [tabs]
    found: dict[str, list[str]] = {}
    current = ["" for _ in tabs]

    def handlers(k: int) -> dict:
        def note(what: str) -> None:
            found.setdefault(current[k], []).append(f"{current[k]}: {what}")

        return {
            "console": lambda m: note(f"console error: {m.text}") if m.type == "error" else None,
            "pageerror": lambda err: note(f"exception: {err}"),
            "requestfailed": lambda req: note(f"request failed: {req.url} ({req.failure})"),
        }

    attached = [(tab, handlers(k)) for k, tab in enumerate(tabs)]
    for tab, hs in attached:
        for event, handler in hs.items():
            tab.on(event, handler)
    anchors: dict[Path, set[str]] = {}
    try:
        for start in range(0, len(pages), len(tabs)):
            batch = list(enumerate(zip(tabs, pages[start : start + len(tabs)], strict=False)))
            for k, (tab, page) in batch:  # start every load, then wait for each
                current[k] = page.relative_to(root).as_posix()
                tab.goto(page.resolve().as_uri(), wait_until="commit")
            for k, (tab, _page) in batch:
                tab.wait_for_load_state("load")
                mine = found.setdefault(current[k], [])
                for src in tab.evaluate(_IMAGES_JS):
                    mine.append(f"{current[k]}: image does not load: {src}")
                for href in sorted(set(tab.evaluate(_LINKS_JS))):
                    problem = _link_problem(href, root, anchors)
                    if problem:
                        mine.append(f"{current[k]}: {problem}")
    finally:
        for tab, hs in attached:
            for event, handler in hs.items():
                tab.remove_listener(event, handler)
    order = [p.relative_to(root).as_posix() for p in pages]
    return [line for name in order for line in sorted(found.get(name, []))]


def _link_problem(href: str, root: Path, anchors: dict[Path, set[str]]) -> str | None:
    """What is wrong with a link of the site, or None (a link to the web is not checked)."""
    url = urlsplit(href)
    if url.scheme != "file":
        return None
    target = Path(unquote(url.path))
    if target.is_dir():
        target = target / "index.html"
    if not target.is_relative_to(root):
        return f"link leaves the site: {href}"
    if not target.is_file():
        return f"broken link: {href}"
    if url.fragment and target.suffix == ".html":
        if unquote(url.fragment) not in _anchors(target, anchors):
            return f"no anchor #{url.fragment} in {href}"
    return None


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--headless", "--no-sandbox", "--disable-gpu",
                  "--disable-background-networking", "--disable-dev-shm-usage"],
        )  # fmt: skip
        yield b
        b.close()


@needs_browser
def test_the_checker_finds_what_is_broken(tmp_path, browser):
    (tmp_path / "sub").mkdir()
    (tmp_path / "ok.png").write_bytes(_PNG_1PX)
    (tmp_path / "good.html").write_text(
        '<html><body><p id="here">x</p><img src="ok.png"><a href="#here">a</a>'
        '<a href="sub/">b</a><a href="https://example.org/">web</a></body></html>'
    )
    (tmp_path / "sub" / "index.html").write_text('<a href="../good.html#here">back</a>')
    (tmp_path / "bad.html").write_text(
        '<html><body><img src="missing.png"><a href="nowhere.html">a</a>'
        '<a href="good.html#gone">b</a><a href="../../outside.html">c</a>'
        "<script>console.error('boom')</script></body></html>"
    )
    page, other = browser.new_page(), browser.new_page()
    good = check_pages(page, tmp_path, [tmp_path / "good.html", tmp_path / "sub" / "index.html"])
    assert good == []
    found = check_pages(page, tmp_path, [tmp_path / "bad.html"])
    # two tabs at once: each problem is its own page's, in the order of the pages
    both = check_pages([page, other], tmp_path, [tmp_path / "bad.html", tmp_path / "good.html"])
    page.close()
    other.close()
    assert both == found
    text = "\n".join(found)
    assert "image does not load: missing.png" in text
    assert "broken link" in text and "nowhere.html" in text
    assert "no anchor #gone" in text
    assert "link leaves the site" in text
    assert "console error: boom" in text


_PNG_1PX = bytes.fromhex(
    "89504e470d0a1a0a0000000d4948445200000001000000010806000000"
    "1f15c4890000000d49444154789c6360f8cfc0f01f0005000201e221bc330000000049454e44ae426082"
)


# -- the claims table ----------------------------------------------------------------------


def _ext(name: str = "magcarrier_docs"):
    """One of the site's extensions (``docs/_ext/<name>.py``), imported."""
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(DOCS / "_ext"))


def ledger_table(csv_path: Path) -> list[list[str]]:
    """The claims of ``claims.csv`` as the report prints them (values by ``format_value``)."""
    from magcarrier.reporting.report import format_value

    return [
        [format_value(r[k]) if k in ("paper", "ours") else r[k] for k in CLAIM_COLUMNS]
        for r in _ext().read_claims(csv_path)
    ]


def _plain(rows: list[list[str]]) -> list[list[str]]:
    """Markdown cells as a browser shows them (code and bold marks gone, ``\\|`` a bar)."""
    return [[c.replace("`", "").replace("**", "").replace("\\|", "|") for c in row] for row in rows]


def report_table(report: Path) -> list[list[str]] | None:
    """The rows of the report's claims table (None when the report has no claims section)."""
    lines = report.read_text(encoding="utf-8").splitlines()
    if "## Claims" not in lines:
        return None
    body = lines[lines.index("## Claims") + 1 :]
    end = next((k for k, ln in enumerate(body) if ln.startswith("## ")), len(body))
    rows = [ln for ln in body[:end] if ln.startswith("| ")][1:]  # the first is the header
    return [[c.strip() for c in r.strip().strip("|").split(" | ")] for r in rows]


_PAGE_TABLE_JS = """() => {
    const sec = document.getElementById('claims');
    const t = sec && sec.querySelector('table');
    if (!t) return null;
    return Array.from(t.querySelectorAll('tbody tr'),
        tr => Array.from(tr.querySelectorAll('td'), td => td.innerText.trim()));
}"""


def page_table(browser_page) -> list[list[str]] | None:
    """The rows of the claims table of the open landing page (None when it shows none)."""
    return browser_page.evaluate(_PAGE_TABLE_JS)


def _synthetic_ledger(path: Path) -> None:
    from magcarrier.reporting.claims import LEDGER_COLUMNS, judge, write_ledger

    recs = []
    for k, (paper, ours) in enumerate([(0.21, 0.2152), (0.34, 0.7089), (None, 3.2e-4)]):
        c = judge(paper, ours, rtol=0.1)
        recs.append(
            {
                "key": f"fig0{k}",
                "section": f"S{k}",
                "item": f"Fig {k}",
                "statement": f"ISE {k}",
                "paper": paper,
                "ours": ours,
                "unit": "mm²·s",
                "ratio": None if paper is None else ours / paper,
                "status": c.status,
                "evidence": c.evidence,
                "basis": c.basis,
            }
        )
    assert set(recs[0]) == set(LEDGER_COLUMNS)
    write_ledger(recs, path)


@needs_browser
def test_claims_fragment_renders_the_ledger(tmp_path, browser):
    """The landing page's generator, its table as a browser shows it and the parsers used on
    the real site, on a ledger that holds claims (the real one may hold none yet)."""
    from markdown_it import MarkdownIt

    ext = _ext()
    _synthetic_ledger(tmp_path)
    md = ext.claims_markdown(tmp_path / "claims.csv")
    page = browser.new_page()
    html = MarkdownIt("commonmark").enable("table").render(md)
    page.set_content(f'<section id="claims">{html}</section>')
    shown = page_table(page)
    page.close()
    assert shown == _plain(ledger_table(tmp_path / "claims.csv"))
    assert shown[0][2:4] == ["0.21", "0.2152"] and shown[2][2] == "—"
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "claims.csv").write_text(",".join(_ledger_columns()) + "\n")
    assert "No claims recorded yet" in ext.claims_markdown(empty / "claims.csv")


def _ledger_columns() -> list[str]:
    from magcarrier.reporting.claims import LEDGER_COLUMNS

    return list(LEDGER_COLUMNS)


def test_only_numpydocs_signature_handler_is_disconnected():
    """The extension removes numpydoc's ``autodoc-process-signature`` listener (a second
    parse of every docstring) and leaves every other listener in place."""
    from numpydoc.numpydoc import mangle_docstrings, mangle_signature
    from sphinx.events import EventListener

    def other(*args):
        return None

    class App:
        def __init__(self):
            self.events = SimpleNamespace(listeners={
                "autodoc-process-signature": [EventListener(1, mangle_signature, 500),
                                              EventListener(2, other, 500)],
                "autodoc-process-docstring": [EventListener(3, mangle_docstrings, 500)],
            })  # fmt: skip
            self.gone = []

        def disconnect(self, listener_id):
            self.gone.append(listener_id)

    app = App()
    _ext("build_speed").without_numpydoc_signatures(app)
    assert app.gone == [1]


def test_numpydoc_template_is_compiled_once_and_renders_as_numpydoc_does(monkeypatch):
    """After the extension's change numpydoc renders each docstring as before, and compiles
    its template at the first docstring only (it compiled it for every one)."""
    from numpydoc import docscrape_sphinx as ds
    from numpydoc import numpydoc as nd

    from magcarrier.control.controllers import PID
    from magcarrier.physics.coil import Coil
    from magcarrier.planning import apf

    objects = [(PID, "class"), (Coil, "class"), (apf.plan, "function"), (apf, "module")]
    expected = [str(ds.get_doc_object(o, what, config={})) for o, what in objects]
    compiles = []

    class Counting(ds.SandboxedEnvironment):
        def get_template(self, *args, **kwargs):
            compiles.append(args)
            return super().get_template(*args, **kwargs)

    monkeypatch.setattr(ds, "SandboxedEnvironment", Counting)
    monkeypatch.setattr(nd, "get_doc_object", ds.get_doc_object)  # numpydoc's, unchanged
    speed = _ext("build_speed")
    speed.numpydoc_template_once()
    assert nd.get_doc_object is not ds.get_doc_object
    got = [str(nd.get_doc_object(o, what, config={})) for o, what in objects * 2]
    assert got == expected * 2
    assert len(compiles) == 1
    before = nd.get_doc_object
    speed.numpydoc_template_once()  # a second set-up in the same process changes nothing
    assert nd.get_doc_object is before


def _decorated(f):
    @functools.wraps(f)
    def wrapper(*args, **kwargs):  # one code object for every function decorated
        return f(*args, **kwargs)

    return wrapper


@_decorated
def _first_decorated(a=1):
    return a


@_decorated
def _second_decorated(b=2.5e-6):
    return b


class _Holder:
    def method(self, x: float = 1e-3) -> float:
        return x

    @property
    def prop(self) -> int:
        return 1


def _closure(k: int):
    def inner() -> int:  # one code object, one source, for every closure made here
        return k

    return inner


class _Unhashable:
    __eq__ = object.__eq__
    __hash__ = None  # type: ignore[assignment]


class _UnhashableMeta(type):
    __eq__ = type.__eq__
    __hash__ = None  # type: ignore[assignment]


class _UnhashableClass(metaclass=_UnhashableMeta):  # a class with a source and no hash
    pass


def _outcome(getsource, obj):
    try:
        return getsource(obj)
    except Exception as err:  # the kind of failure, compared below
        return type(err)


def test_getsource_once_answers_what_inspect_answers(monkeypatch):
    """Each object's source (or the kind of failure) twice, in turns, as inspect gives it:
    two functions behind one decorator's wrapper, a method bound and unbound, a class, a
    module, lambdas and closures of one factory, a class without a hash, and objects inspect
    refuses (a built-in, a property, an unhashable instance, a cycle of ``__wrapped__``)."""
    speed = _ext("build_speed")
    monkeypatch.setattr(inspect, "getsource", inspect.getsource)  # undone after the test
    original = inspect.getsource
    cycle = functools.partial(len)
    cycle.__wrapped__ = cycle  # type: ignore[attr-defined]
    closures = [_closure(k) for k in range(2)]
    objects = [_first_decorated, _second_decorated, _Holder.method, _Holder().method, _Holder,
               speed, closures[0], closures[1], lambda y=3: y, len, int, _Holder.prop,
               _Unhashable(), _UnhashableClass, cycle]  # fmt: skip
    expected = [_outcome(original, o) for o in objects]
    assert expected[0] != expected[1] and isinstance(expected[0], str)
    speed.getsource_once()
    assert inspect.getsource is not original
    got = [_outcome(inspect.getsource, o) for o in objects + objects[::-1]]
    assert got == expected + expected[::-1]
    remembered = inspect.getsource
    speed.getsource_once()  # a second set-up in the same process changes nothing
    assert inspect.getsource is remembered


_PARTS = ("a", "b", "mod", "Scene", "plan", "float", "x")
_dotted = st.lists(st.sampled_from(_PARTS), min_size=1, max_size=3).map(".".join)


@given(
    names=st.lists(
        st.tuples(_dotted, st.sampled_from(["class", "function", "data", "attribute", "method"])),
        max_size=12,
    ),
    later=st.lists(st.tuples(_dotted, st.just("class")), max_size=3),
    queries=st.lists(
        st.tuples(
            st.one_of(st.none(), _dotted),
            st.one_of(st.none(), st.sampled_from(_PARTS)),
            st.one_of(_dotted, _dotted.map(lambda n: n + "()"), st.sampled_from(["", "()", "a."])),
            st.sampled_from([None, "class", "func", "data", "attr", "meth", "obj", "mod"]),
            st.sampled_from([0, 1]),
        ),
        min_size=1,
        max_size=8,
    ),
)
@settings(max_examples=150, deadline=None)
def test_indexed_python_domain_finds_what_sphinx_finds(names, later, queries):
    """Against Sphinx's own find_obj on the same objects, in both search modes, before and
    after objects are added."""
    from sphinx.domains.python import ObjectEntry, PythonDomain

    indexed = _ext("build_speed").IndexedPythonDomain
    objects = {n: ObjectEntry("page", n, kind, False) for n, kind in names}
    plain = PythonDomain(SimpleNamespace(domaindata={}))
    fast = indexed(SimpleNamespace(domaindata={}))
    plain.data["objects"] = objects
    fast.data["objects"] = objects  # the same dict: additions reach both
    for _ in ("before", "after"):
        for q in queries:
            assert fast.find_obj(None, *q) == plain.find_obj(None, *q), q
        for n, kind in later:
            objects[n] = ObjectEntry("page", n, kind, False)


def test_missing_ledger_stops_the_build(tmp_path):
    res = _sphinx(tmp_path, "-D", f"magcarrier_figures={tmp_path / 'nothing'}")
    assert res.returncode != 0
    assert "run make figures first" in res.stdout + res.stderr


# -- the built site ------------------------------------------------------------------------


@needs_browser
def test_every_page_loads_with_its_images_and_links(site, browser):
    # _static/ holds the theme's files (one is an HTML template fragment), not pages
    pages = sorted(p for p in site.rglob("*.html") if "_static" not in p.relative_to(site).parts)
    stems = sorted(p.stem for p in (ROOT / "notebooks").glob("*.ipynb") if p.name[0] != "_")
    executed = [s for s in stems if (ROOT / "build" / "notebooks" / f"{s}.ipynb").is_file()]
    assert {f"notebooks/{s}.html" for s in executed} <= {
        p.relative_to(site).as_posix() for p in pages
    }
    for must in ("index.html", "cli.html", "rig/index.html", "rig/datasets.html",
                 "api/index.html", "api/generated/magcarrier.physics.html"):  # fmt: skip
        assert (site / must).is_file(), must
    # one tab: on 2 cores two tabs at once were no faster
    page = browser.new_page(viewport={"width": 1200, "height": 900})
    t0 = time.perf_counter()
    problems = check_pages(page, site, pages)
    page.close()
    print(f"{len(pages)} pages checked in {time.perf_counter() - t0:.1f} s")
    assert problems == [], "\n".join(problems[:50])


@needs_browser
def test_landing_page_claims_equal_the_ledger_and_the_report(site, browser):
    page = browser.new_page()
    page.goto((site / "index.html").as_uri(), wait_until="load")
    shown = page_table(page)
    text = page.inner_text("#claims")
    page.close()
    ledger = ledger_table(FIGURES / "claims.csv")
    report = report_table(FIGURES / "REPORT.md")
    if not ledger:
        assert shown is None and "No claims recorded yet" in text
        assert report is None  # the report opens with no claims table either
        return
    assert shown == _plain(ledger)
    assert report is not None and _plain(report) == _plain(ledger)


def _python_objects(site: Path) -> dict[str, tuple[str, str]]:
    """``name → (role, page#anchor)`` of every Python object of the site's inventory
    (``objects.inv``; a ``$`` at the end of its address stands for the name)."""
    header, _, body = (site / "objects.inv").read_bytes().partition(b"zlib.\n")
    assert header.startswith(b"# Sphinx inventory version 2")
    found = {}
    for line in zlib.decompress(body).decode("utf-8").splitlines():
        m = re.match(r"(\S+) py:(\w+) -?\d+ (\S+)", line)
        if m:
            uri = m.group(3)
            found[m.group(1)] = (m.group(2), uri[:-1] + m.group(1) if uri.endswith("$") else uri)
    return found


def test_api_reference_documents_every_public_name(site):
    """Every public package has a page, every public module is described on its package's
    page, and every name of every ``__all__`` is described once, in the module that
    defines it (the one a package's table links to)."""
    ext = _ext()
    objects = _python_objects(site)
    modules = ext.public_modules()
    assert {"magcarrier.physics", "magcarrier.rig.run.dataset", "magcarrier.cli"} <= set(modules)
    assert [m for m in modules if objects.get(m, ("",))[0] != "module"] == []
    assert [f"{mod}.{name}" for (mod, name), home in ext.homes().items()
            if f"{home}.{name}" not in objects] == []  # fmt: skip
    packages = ext.public_packages()
    assert {"magcarrier", "magcarrier.rig.run", "magcarrier.control"} <= set(packages)
    assert "magcarrier.control.kernel" not in packages
    pages = sorted(p.stem for p in (site / "api" / "generated").glob("*.html"))
    assert pages == sorted(packages)
    for m in modules:
        page = m if m in packages else m.rpartition(".")[0]  # a module: its package's page
        assert objects[m][1] == f"api/generated/{page}.html#module-{m}", m
