"""The page's panels: one module per tab, each ``build(dash)`` adds its widgets to the current tab."""
