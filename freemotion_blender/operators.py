"""Generate and Cancel.

Generate checks everything a user can fix before any work starts and reports it with
``self.report({'ERROR'}, …)``; then, interactively, it runs the model on a worker thread and stays
modal: a window-manager timer copies progress into ``window_manager.freemotion_status`` and,
when the worker is done, applies the result on the main thread. Only the main thread touches
bpy. Esc or the Cancel button raise the cancel flag, which the sampler checks every step.

Results are applied only when every character succeeded, all of them in one operator call, so
Blender records the whole run as one undo step (the operator has the UNDO flag; scripts that want
the step pass ``undo=True``: ``bpy.ops.freemotion.generate('EXEC_DEFAULT', True)``).

In background mode (``blender -b``, bpy as a module) modal operators do not run: ``invoke``
falls back to ``execute``, which generates synchronously.
"""

from __future__ import annotations

import threading
import traceback

import bpy

from . import preferences, scene_run
from ._core import scene as core_scene

TIMER_SECONDS = 0.1


def describe(exc: Exception, what: str) -> str:
    """The message to show for ``exc``: a user error as is, a bug with a pointer to the console."""
    if isinstance(exc, core_scene.GenerationError):
        return str(exc)
    traceback.print_exception(exc)
    return f"{what} failed ({type(exc).__name__}: {exc}); see the system console for details"


class Job:
    """One generation on a worker thread; the main thread reads ``progress`` and the outcome."""

    def __init__(self, plan: scene_run.Plan, checkpoint, threads: int):
        self.plan = plan
        self.checkpoint = checkpoint
        self.threads = threads
        self.cancel_event = threading.Event()
        self.done = threading.Event()
        self.progress: tuple[int, int, int, int] | None = None  # replaced whole: atomic for readers
        self.motions = None
        self.error: str | None = None
        self.cancelled = False
        self.thread = threading.Thread(target=self._run, name="FreeMotion generation", daemon=True)

    def _on_progress(self, person: int, person_count: int, step: int, step_count: int) -> None:
        self.progress = (person, person_count, step, step_count)

    def _run(self) -> None:
        try:
            scene_run.use_threads(self.threads)
            self.motions = scene_run.run(
                self.plan, self.checkpoint, self._on_progress, self.cancel_event.is_set
            )
        except Exception as exc:
            self.cancelled = isinstance(exc, core_scene.Cancelled)
            self.error = describe(exc, "Generation")
        finally:
            self.done.set()

    def start(self) -> None:
        self.thread.start()


_job: Job | None = None


def running() -> bool:
    return _job is not None and not _job.done.is_set()


def _status(context):
    return context.window_manager.freemotion_status


def _set_status(context, message: str, is_error: bool = False) -> None:
    status = _status(context)
    status.message = message
    status.is_error = is_error


def _redraw(context) -> None:
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                for region in area.regions:
                    if region.type == "UI":
                        region.tag_redraw()


class FREEMOTION_OT_generate(bpy.types.Operator):
    """Generate motion for every character and key it onto their armatures (one undo step)"""

    bl_idname = "freemotion.generate"
    bl_label = "Generate"
    bl_options = {"REGISTER", "UNDO"}

    only_active: bpy.props.BoolProperty(
        name="Only the Selected Character",
        description=(
            "Generate a new take of the selected character alone, reacting to the others as they are "
            "now animated; their rigs are not changed"
        ),
        default=False,
        options={"SKIP_SAVE"},
    )

    _timer = None

    @classmethod
    def poll(cls, context):
        from . import library

        if running():
            cls.poll_message_set("A generation is already running")
            return False
        if library.running():
            cls.poll_message_set("Teaching is running; generate when it is done")
            return False
        return context.scene is not None

    def _fail(self, context, message: str) -> set[str]:
        self.report({"ERROR"}, message)
        _set_status(context, message, is_error=True)
        return {"CANCELLED"}

    def _prepare(self, context) -> scene_run.Plan | str:
        """The plan, or the message saying why there is none; nothing is changed either way."""
        try:
            only = context.scene.freemotion.active_index if self.only_active else None
            plan = scene_run.build_plan(context.scene, only)
            scene_run.check_request(plan, preferences.checkpoint(context))
        except Exception as exc:
            return describe(exc, "Checking the characters")
        return plan

    def _apply(self, context, plan, motions) -> set[str]:
        try:
            summary = scene_run.apply(context, plan, motions)
        except Exception as exc:
            return self._fail(context, describe(exc, "Keying the motion"))
        warnings = list(dict.fromkeys(w for m in motions for w in getattr(m, "warnings", ())))
        if warnings:  # generated, but not all of the prompt was read: say so where the user looks
            summary = f"{summary} {' '.join(warnings)}"
            self.report({"WARNING"}, summary)
        else:
            self.report({"INFO"}, summary)
        _set_status(context, summary)
        return {"FINISHED"}

    def execute(self, context):
        """Synchronous: validate, generate, apply. Used in background mode and by scripts."""
        plan = self._prepare(context)
        if isinstance(plan, str):
            return self._fail(context, plan)
        _set_status(context, "Generating…")
        try:
            scene_run.use_threads(preferences.cpu_threads(context))
            motions = scene_run.run(plan, preferences.checkpoint(context))
        except Exception as exc:
            return self._fail(context, describe(exc, "Generation"))
        return self._apply(context, plan, motions)

    def invoke(self, context, event):
        global _job
        if bpy.app.background:
            return self.execute(context)
        plan = self._prepare(context)
        if isinstance(plan, str):
            return self._fail(context, plan)
        _job = Job(plan, preferences.checkpoint(context), preferences.cpu_threads(context))
        status = _status(context)
        status.running = True
        status.person, status.person_count = 1, len(plan.characters)
        status.step, status.step_count = 0, plan.request.settings.steps
        _set_status(context, "Loading the model…")
        wm = context.window_manager
        wm.progress_begin(0, 1)
        self._timer = wm.event_timer_add(TIMER_SECONDS, window=context.window)
        wm.modal_handler_add(self)
        _job.start()
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = _job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel_event.set()
            _set_status(context, "Cancelling…")
            return {"RUNNING_MODAL"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        status = _status(context)
        if job.progress is not None:
            person, count, step, steps = job.progress
            status.person, status.person_count, status.step, status.step_count = (
                person + 1,
                count,
                step,
                steps,
            )
            if not job.cancel_event.is_set():
                _set_status(context, f"Generating character {person + 1} of {count}…")
            context.window_manager.progress_update(status.fraction())
        _redraw(context)
        if not job.done.is_set():
            return {"RUNNING_MODAL"}
        self._finish(context)
        if job.error is not None:
            if job.cancelled:
                self.report({"WARNING"}, job.error)
                _set_status(context, job.error)
                return {"CANCELLED"}
            return self._fail(context, job.error)
        return self._apply(context, job.plan, job.motions)

    def _finish(self, context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        _status(context).running = False
        _redraw(context)

    def cancel(self, context):
        """Blender ends the modal operator (file load, window closed): stop the worker too."""
        if _job is not None:
            _job.cancel_event.set()
        self._finish(context)


class FREEMOTION_OT_cancel(bpy.types.Operator):
    """Stop the running generation; nothing is changed in the scene"""

    bl_idname = "freemotion.cancel"
    bl_label = "Cancel"
    bl_options = {"INTERNAL"}

    @classmethod
    def poll(cls, context):
        return running() and not _job.cancel_event.is_set()

    def execute(self, context):
        _job.cancel_event.set()
        _set_status(context, "Cancelling…")
        return {"FINISHED"}


def unused_actions() -> list:
    """Actions FreeMotion wrote (they carry ``freemotion_keys``) that nothing uses any more: no
    object, NLA strip or other datablock, only the fake user each run gives the take it replaces."""
    return [a for a in bpy.data.actions if "freemotion_keys" in a and a.users - int(a.use_fake_user) == 0]


class FREEMOTION_OT_remove_unused_actions(bpy.types.Operator):
    """Delete the earlier FreeMotion takes that no rig uses any more (each run keeps the replaced
    take with a fake user); actions you made yourself are never touched"""

    bl_idname = "freemotion.remove_unused_actions"
    bl_label = "Remove Unused Takes"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if running():
            cls.poll_message_set("A generation is running")
            return False
        return True

    def execute(self, context):
        unused = unused_actions()
        for action in unused:
            bpy.data.actions.remove(action)
        message = f"Removed {len(unused)} unused FreeMotion take{'s' if len(unused) != 1 else ''}"
        self.report({"INFO"}, message)
        _set_status(context, message)
        return {"FINISHED"}


classes = (FREEMOTION_OT_generate, FREEMOTION_OT_cancel, FREEMOTION_OT_remove_unused_actions)


def unregister_jobs() -> None:
    """Raise the cancel flag of a running job when the add-on is disabled."""
    if _job is not None:
        _job.cancel_event.set()
