"""hitme.outputs: a command's output files, written together or not at all."""

from __future__ import annotations

import errno
import os
import signal

import pytest

from hitme.errors import InputError, OutputError, OverwriteError
from hitme.outputs import Interrupted, Outputs, interrupts


def _files(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_all_outputs_appear_together_at_the_end(tmp_path):
    with Outputs() as out:
        out.file(tmp_path / "a.csv")
        out.file(tmp_path / "b.json", "--json")
        out.write_text(tmp_path / "a.csv", "a\n")
        out.write_text(tmp_path / "b.json", "{}\n")
        # staged beside their targets, not yet published
        assert not (tmp_path / "a.csv").exists() and not (tmp_path / "b.json").exists()
        assert len(list(tmp_path.glob(".a.csv.*.tmp"))) == 1
    assert (tmp_path / "a.csv").read_text() == "a\n" and (tmp_path / "b.json").read_text() == "{}\n"
    assert _files(tmp_path) == ["a.csv", "b.json"]
    assert (tmp_path / "a.csv").stat().st_mode & 0o777 == 0o666 & ~_umask()


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_an_exception_leaves_nothing_not_even_created_folders(tmp_path):
    (tmp_path / "keep.csv").write_text("mine\n")
    with pytest.raises(RuntimeError), Outputs(force=True) as out:
        out.file(tmp_path / "keep.csv")
        out.folder(tmp_path / "new" / "deeper", "--debug", names=("x.png",))
        out.write_text(tmp_path / "keep.csv", "replaced\n")
        out.write_bytes(tmp_path / "new" / "deeper" / "x.png", b"png")
        out.write_bytes(tmp_path / "new" / "deeper" / "throw_1.png", b"png")  # staged by name
        raise RuntimeError("the work failed")
    assert _files(tmp_path) == ["keep.csv"]
    assert (tmp_path / "keep.csv").read_text() == "mine\n"


def test_interrupted_is_cleaned_up_like_any_exception(tmp_path):
    with pytest.raises(Interrupted), Outputs() as out:
        out.folder(tmp_path / "dbg", "--debug", names=("a.csv",))
        out.write_text(tmp_path / "dbg" / "a.csv", "x")
        raise Interrupted(signal.SIGINT)
    assert _files(tmp_path) == []


def test_sigterm_raises_interrupted_once_inside_interrupts(tmp_path):
    with pytest.raises(Interrupted) as info, interrupts():
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(10**6):  # the handler runs between bytecodes
            pass
    assert info.value.exit_code == 128 + signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_an_error_the_signal_caused_leaves_as_the_interrupt(tmp_path):
    """A signal that breaks off an import surfaces as ``ImportError: initialization failed``
    (seen in CI: matplotlib's Agg backend loading under SIGINT); it is still the interrupt."""
    with pytest.raises(Interrupted) as info, interrupts(), Outputs() as out:
        out.write_text(out.file(tmp_path / "a.csv"), "x")
        try:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10**6):  # the handler runs between bytecodes
                pass
        except Interrupted:
            raise ImportError("initialization failed") from None
    assert info.value.exit_code == 130
    assert isinstance(info.value.__cause__, ImportError)
    assert _files(tmp_path) == []
    with pytest.raises(ValueError), interrupts():  # no signal: an error is an error
        raise ValueError("x")


def test_a_failed_publication_undoes_the_others(tmp_path):
    (tmp_path / "old.csv").write_text("old\n")
    out = Outputs(force=True)
    out.file(tmp_path / "old.csv")
    out.file(tmp_path / "new.csv")
    out.write_text(tmp_path / "old.csv", "replaced\n")
    out.write_text(tmp_path / "new.csv", "new\n")
    out._outputs[1].temp.unlink()  # its publication will fail
    with pytest.raises(FileNotFoundError):
        out.commit()
    assert _files(tmp_path) == ["old.csv"]
    assert (tmp_path / "old.csv").read_text() == "old\n"  # the replaced file is restored


def test_exclusive_creation_another_process_got_there_first(tmp_path):
    """Checked when declared and again when published: the second gets the "exists" error."""
    target = tmp_path / "bounces.csv"
    out = Outputs()
    out.file(target)
    out.write_text(target, "second run\n")
    target.write_text("first run\n")  # another run published meanwhile
    with pytest.raises(OverwriteError, match="exists"):
        out.commit()
    assert target.read_text() == "first run\n"
    assert _files(tmp_path) == ["bounces.csv"]


def test_existing_output_needs_force_or_replace(tmp_path):
    (tmp_path / "a.csv").write_text("x")
    with pytest.raises(OverwriteError, match="--force"):
        Outputs().file(tmp_path / "a.csv")
    with Outputs() as out:  # --merge: rewrite it
        out.write_text(out.file(tmp_path / "a.csv", replace=True), "merged")
    assert (tmp_path / "a.csv").read_text() == "merged"


def test_an_output_may_not_be_an_input_force_or_not(tmp_path):
    video = tmp_path / "overhead.mp4"
    video.write_bytes(b"video")
    for force in (False, True):
        with pytest.raises(OutputError, match=r"-o .*overhead.mp4: is also VIDEO"):
            Outputs(force=force, inputs={"VIDEO": video}).file(video)
    # the same file by another name: a relative path, a symbolic link, a hard link
    (tmp_path / "sym.mp4").symlink_to(video)
    os.link(video, tmp_path / "hard.mp4")
    for name in ("sym.mp4", "hard.mp4", "./sub/../overhead.mp4"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        with pytest.raises(OutputError, match="is also VIDEO"):
            Outputs(force=True, inputs={"VIDEO": video}).file(tmp_path / name)
    assert video.read_bytes() == b"video"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hard.mp4", "overhead.mp4", "sub",
                                                          "sym.mp4"]


def test_two_outputs_may_not_be_one_file(tmp_path):
    out = Outputs(force=True)
    out.file(tmp_path / "run.csv")
    with pytest.raises(OutputError, match="--detections .*run.csv: is also -o"):
        out.file(tmp_path / "run.csv", "--detections")
    out.discard()
    # a file of an output folder named by another output
    out = Outputs()
    out.folder(tmp_path / "dbg", "--debug", names=("observations.csv",))
    with pytest.raises(OutputError, match="is also --debug"):
        out.file(tmp_path / "dbg" / "observations.csv")
    with pytest.raises(OutputError, match="is also --debug"):
        out.file(tmp_path / "dbg")
    out.discard()
    assert _files(tmp_path) == []


def test_folders_and_names(tmp_path):
    with pytest.raises(InputError, match="names a folder"):
        Outputs().file(str(tmp_path / "newdir") + "/")
    with pytest.raises(InputError, match="output folder does not exist"):
        Outputs().file(tmp_path / "nope" / "a.csv")
    with pytest.raises(InputError, match="is a folder"):
        Outputs(force=True).file(tmp_path)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(OverwriteError, match="not empty"):
        Outputs().folder(tmp_path / "full", "--debug", empty=True)
    with pytest.raises(ValueError, match="not a declared output"):
        Outputs().stage(tmp_path / "a.csv")
    assert _files(tmp_path) == ["full", "full/x"]


def test_declared_but_never_written_outputs_are_dropped(tmp_path):
    with Outputs() as out:
        out.file(tmp_path / "written.csv")
        out.file(tmp_path / "unwritten.csv")
        out.folder(tmp_path / "empty", "--debug")
        out.write_text(tmp_path / "written.csv", "x")
    assert _files(tmp_path) == ["written.csv"]


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EFBIG, errno.EACCES, errno.EROFS])
def test_oserror_while_writing_is_one_line_naming_the_output(tmp_path, code):
    target = tmp_path / "truth.csv"
    with pytest.raises(OutputError) as info, Outputs() as out:
        tmp = out.stage(out.file(target))
        raise OSError(code, os.strerror(code), str(tmp))  # as a failing write reports it
    assert str(info.value) == f"{target}: cannot write it ({os.strerror(code)})"
    with pytest.raises(OutputError, match=f"truth.csv: cannot write it .{os.strerror(code)}"), \
            Outputs() as out:
        out.stage(out.file(target))
        raise OSError(code, os.strerror(code))  # a file object's write names no file
    assert _files(tmp_path) == []


def test_an_oserror_of_something_else_is_left_alone(tmp_path):
    with pytest.raises(FileNotFoundError), Outputs() as out:
        out.file(tmp_path / "a.csv")
        open(tmp_path / "missing-input.csv")  # noqa: SIM115
    assert _files(tmp_path) == []


def test_an_unwritable_folder_is_refused_at_declaration(tmp_path, monkeypatch):
    """Staging creates the temporary file at once, so no permission fails before the work
    (an EACCES injected: as root chmod does not refuse; the end-to-end test uses a mount)."""
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", kwargs.get("dir"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(OutputError, match=r"a.csv: cannot write it \(Permission denied\)"):
        Outputs().file(tmp_path / "a.csv")
    assert _files(tmp_path) == []
