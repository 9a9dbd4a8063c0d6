"""Library parameter names become option names in the CLI's messages, and only those."""

from __future__ import annotations

import pickle

from geotrack_cli.messages import FLAGS, cli_message

from geotrack.errors import InfeasibleError, InputError


def test_parameters_become_options():
    exc = InputError("n_scenarios must be >= 1, got 0", params=("n_scenarios",))
    assert cli_message(exc) == "--scenarios must be >= 1, got 0"
    exc = InputError("config: bogus: not a settable PlanConfig field", params=("config",))
    assert cli_message(exc) == "--set: bogus: not a settable PlanConfig field"


def test_paths_quoted_values_and_unlisted_names_stay():
    exc = InputError(
        "/tmp/test_needs_resume0/run.json: pass resume, not 'resume' or resume.json; seed",
        params=("resume",),
    )
    assert cli_message(exc) == (
        "/tmp/test_needs_resume0/run.json: pass --resume, not 'resume' or resume.json; seed"
    )
    assert cli_message(InputError("roads: none")) == "roads: none"  # no params: unchanged


def test_every_flag_is_an_option_and_params_survive_pickling():
    assert all(flag.startswith("--") for flag in FLAGS.values())
    exc = pickle.loads(pickle.dumps(InfeasibleError("use a bbox", params=("bbox",))))
    assert isinstance(exc, InfeasibleError) and exc.params == ("bbox",)
    assert cli_message(exc) == "use a --bbox"
