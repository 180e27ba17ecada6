"""The browser dashboard: a viser page that observes and steers a loop through Zenoh."""
