"""The log's vocabulary: how a reader tells an abort and a camera's end from the events."""

from __future__ import annotations


def test_an_abort_is_read_from_its_events_name_and_an_older_logs_from_its_text():
    from nao_lab.log.schemas import ABORT_EVENT_PREFIX, TRIAL_EVENT_NAME, abort_event_text, abort_of_event, is_camera_ended_event

    text = abort_event_text("tags_lost", "the stance foot's tag has not been seen for 2.01 s (timeout 2.0 s): check the view")
    assert abort_of_event(ABORT_EVENT_PREFIX + "tags_lost", text) == (
        "tags_lost",
        "the stance foot's tag has not been seen for 2.01 s (timeout 2.0 s): check the view",
    )
    assert abort_of_event(TRIAL_EVENT_NAME, text) == ("tags_lost", "the stance foot's tag has not been seen for 2.01 s (timeout 2.0 s): check the view")
    # a reason in the name wins over a text that looks like another abort's
    assert abort_of_event(ABORT_EVENT_PREFIX + "e-stop", "abort (e-stop): pressed (on the page)") == ("e-stop", "pressed (on the page)")
    assert abort_of_event(TRIAL_EVENT_NAME, "phase: stop (tags_lost: ...)") is None
    assert abort_of_event("nao_lab.trial.start", text) is None  # another component's text is not the runner's abort
    assert is_camera_ended_event("nao_lab.trial.camera_ended", "anything") and is_camera_ended_event(TRIAL_EVENT_NAME, "camera ended: no more frames")
    assert not is_camera_ended_event(TRIAL_EVENT_NAME, "step 3: left foot down")
