"""The simulated world: procedural articulated furniture, scene families, rendering and ground truth.

Entry points: ``scene.build_scene(name, seed)`` / ``scene.scene_names()`` /
``scene.build_object_scene(kind, seed)``, ``render.render_scene`` / ``render.save_png``,
``user_scene.load_user_scene(path)``, the catalogue registry ``catalogue.KINDS``.
Only the simulator and the evaluators may read ``ground_truth``.
"""
