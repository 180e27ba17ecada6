"""Zenoh adapters of the robot link: sessions, plant node, controller node, the local loop."""
