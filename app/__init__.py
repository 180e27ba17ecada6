"""The shell: loops that join plant and controller, scenarios, CLI, Zenoh nodes, dashboard."""
