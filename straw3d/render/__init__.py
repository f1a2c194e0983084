"""The render stage: a berry asset -> its annotated views (docs/render.md)."""

from straw3d import public_api

__all__ = public_api(globals(), {
    "RenderConfig": "straw3d.render.config",  # the `render:` section of a config file
    "plan_views": "straw3d.render.plan",  # the views a berry gets: pure numpy, no Blender
    "render_berry": "straw3d.render.views",  # render + annotate one berry -> list[Sample]
    "render_views": "straw3d.render.views",  # any views, raw RGBA (lower level)
})
