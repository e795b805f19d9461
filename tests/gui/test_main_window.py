"""The studio window on the virtual profile: tabs, device/task/notification panels, settings."""
from __future__ import annotations

import threading

from PySide6.QtCore import Qt

from app.tabs import TABS
from devices.profile import ROLES
from widgets.common.tasks import TaskProgress

EXPECTED_TABS = ["Scanner calibration", "Space-time viewer", "Guided scan", "BRRDF planning",
                 "Wave synthesis"]


def test_the_workflow_tabs_in_order(studio):
    titles = [studio.tab_widget.tabText(i) for i in range(studio.tab_widget.count())]
    assert titles == EXPECTED_TABS == [spec.title for spec in TABS]
    for tab in studio.tabs:
        assert tab.roles, f"{tab.key} names the devices it uses"
        for role in tab.roles:
            assert role in tab.device_labels


def test_device_panel_shows_every_role_connected_on_virtual_profile(studio):
    panel = studio.device_panel
    for role in ROLES:
        item = panel.role_items[role]
        slot = studio.context.devices.slot(role)
        assert item.text(2) == slot.config.plugin
        assert item.text(3) == slot.config.url
        assert item.text(1) == "connected", f"{role}: {slot.error}"
    # every tab's "devices used" label reflects the same state — but the BRRDF tab's: the
    # virtual rig has no goniometer camera, so that tab measures on its own goniometer
    for tab in studio.tabs:
        for role, label in tab.device_labels.items():
            if tab.key == "brrdf":
                assert "the tab's own virtual goniometer" in label.text()
                assert label.text().startswith("sim-gonio-camera" if role == "camera" else
                                               studio.context.devices.slot(role).config.plugin)
            else:
                assert "connected" in label.text()


def test_device_panel_lists_plugins_with_health(studio):
    root = studio.device_panel.plugins_root
    names = {root.child(i).text(0): root.child(i).text(1) for i in range(root.childCount())}
    assert names.keys() == set(studio.context.plugins)
    assert all(health == "ok" for health in names.values()), names


def test_task_panel_shows_progress_and_cancels(qtbot, studio):
    context = studio.context
    release = threading.Event()

    def job():
        for i in range(1000):
            yield TaskProgress(min(i / 10, 0.5), f"frame {i}")
            if release.wait(0.01):
                return

    task = context.tasks.submit(job, name="test acquisition")
    row = studio.task_panel.rows[task.id]
    qtbot.waitUntil(lambda: row.bar.value() == 500, timeout=5000)
    assert row.name.text() == "test acquisition"
    assert row.message.text().startswith("frame")
    assert row.cancel_button.isEnabled()
    with qtbot.waitSignal(task.cancelled, timeout=5000):
        qtbot.mouseClick(row.cancel_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: row.bar.format() == "cancelled")
    assert not row.cancel_button.isEnabled()
    release.set()


def test_failed_task_becomes_an_error_notification_with_traceback(qtbot, studio):
    panel = studio.notification_panel
    before = panel.list.topLevelItemCount()

    def fails():
        raise RuntimeError("turntable did not reach 90°")

    task = studio.context.tasks.submit(fails, name="move turntable")
    qtbot.waitUntil(lambda: panel.list.topLevelItemCount() == before + 1, timeout=5000)
    item = panel.list.topLevelItem(0)
    assert item.text(1) == "error"
    assert "move turntable failed" in item.text(2) and "90°" in item.text(2)
    panel.list.setCurrentItem(item)
    assert "Traceback" in panel.details.toPlainText()
    assert task.state == "failed"


def test_warning_logged_from_a_device_thread_reaches_the_panel(qtbot, studio):
    import logging

    panel = studio.notification_panel
    thread = threading.Thread(
        target=lambda: logging.getLogger("devices.test").warning("filter wheel slipped"),
        name="test-device-thread")
    thread.start()
    thread.join()
    qtbot.waitUntil(lambda: any("filter wheel slipped" in panel.list.topLevelItem(i).text(2)
                                for i in range(panel.list.topLevelItemCount())), timeout=5000)
    qtbot.waitUntil(lambda: "filter wheel slipped" in panel.log_view.toPlainText())


def test_settings_restore_tab_and_geometry(qtbot, make_studio):
    first = make_studio(connect=False)
    first.tab_widget.setCurrentIndex(2)
    first.resize(1280, 800)            # the smallest size the studio supports
    first.close()
    second = make_studio(connect=False)
    assert second.tab_widget.currentIndex() == 2
    assert (second.width(), second.height()) == (first.width(), first.height()) == (1280, 800)


def test_reconnect_after_device_failure(qtbot, studio):
    from devices.errors import DeviceDisconnected

    controller = studio.context.devices
    controller.report_failure("turntable", DeviceDisconnected("cable pulled", port="sim://rig"))
    item = studio.device_panel.role_items["turntable"]
    assert item.text(1) == "error"
    assert "cable pulled" in item.toolTip(1)
    studio.device_panel.tree.setCurrentItem(item)
    assert studio.device_panel.reconnect_button.isEnabled()
    qtbot.mouseClick(studio.device_panel.reconnect_button, Qt.LeftButton)
    qtbot.waitUntil(lambda: item.text(1) == "connected", timeout=10000)
