"""The advice for a worker without wmr-cosim works: no package index has wmr-cosim, so it names
the wheel the client was installed from, or the `pip wheel` command for its checkout."""
from __future__ import annotations

import json

from wmr_cosim import __version__
from wmr_cosim.sweep.worker import install_advice, wheel_name, worker_problem


def test_installed_from_a_wheel_names_that_file():
    url = json.dumps({"url": "file:///home/me/dl/wmr_cosim-0.2.0-py3-none-any.whl", "archive_info": {}})
    assert install_advice("0.2.0", url) == ("copy /home/me/dl/wmr_cosim-0.2.0-py3-none-any.whl to the worker "
                                            "and run `pip install wmr_cosim-0.2.0-py3-none-any.whl` there")


def test_installed_from_a_checkout_says_how_to_build_the_wheel():
    url = json.dumps({"url": "file:///work/my%20checkout", "dir_info": {"editable": True}})
    assert install_advice("0.2.0", url) == ("build the wheel with `pip wheel --no-deps /work/my checkout -w dist`, "
                                            "copy dist/wmr_cosim-0.2.0-py3-none-any.whl to the worker and run "
                                            "`pip install wmr_cosim-0.2.0-py3-none-any.whl` there")


def test_no_record_still_names_the_wheel_and_never_an_index_version():
    for record in ("", "not json", json.dumps({"url": "https://example.org/x.tar.gz"})):
        advice = install_advice("0.2.0", record)
        assert "pip install wmr_cosim-0.2.0-py3-none-any.whl" in advice and "==" not in advice


def test_the_worker_messages_carry_the_advice_of_this_installation():
    info = {"host": "node7", "pid": 5121, "python": "3.11.7", "missing": True, "module": "wmr_cosim",
            "error": "ModuleNotFoundError: No module named 'wmr_cosim'"}
    msg = worker_problem("tcp://10.0.0.7:40233", info, __version__)
    assert msg.startswith("Dask worker tcp://10.0.0.7:40233 (host node7, pid 5121, Python 3.11.7) cannot import "
                          f"wmr_cosim (ModuleNotFoundError: No module named 'wmr_cosim'); install this client's "
                          f"wmr-cosim {__version__} in the worker's environment: ")
    assert msg.endswith("(docs/sweeps.md: Running on a cluster)") and install_advice(__version__) in msg
    assert wheel_name(__version__) in msg and "==" not in msg
    old = worker_problem("tcp://10.0.0.7:40233", {**info, "missing": False, "version": "0.1.0"}, __version__)
    assert f"runs wmr-cosim 0.1.0 but this client runs wmr-cosim {__version__}; install the client's" in old
    assert "==" not in old


def test_a_wheel_installed_as_the_advice_says_names_its_own_file(cluster_venvs):
    """The cluster tests' worker venv holds the wheel installed by `pip install WHEEL` (the
    advice's command): its wmr-cosim runs, and its advice names that wheel file."""
    import subprocess

    python = cluster_venvs["wheel"] / "bin" / "python"
    code = ("import wmr_cosim; from wmr_cosim.sweep.worker import install_advice; "
            "print(install_advice(wmr_cosim.__version__))")
    p = subprocess.run([str(python), "-c", code], capture_output=True, text=True, timeout=120,
                       cwd=cluster_venvs["wheel"])
    assert p.returncode == 0, p.stderr
    wheel = cluster_venvs["wheel_file"]
    assert p.stdout.strip() == f"copy {wheel} to the worker and run `pip install {wheel.name}` there"
