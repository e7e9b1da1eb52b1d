"""OGRE 14.6's per-frame stencil shadow cost, frame by frame: run by ``bench/perlight.py`` in the OGRE venv
(``../shared/peers/README.md``), not by svkit's own Python.

The scene and the lights are those of ``../shared/peers/ogre_perlight.py``: an icosphere
(``trimesh.creation.icosphere(k)`` at z = 1.5) over an 8×8×0.1 floor box, a point light moved every frame
through the ten positions (2 + 0.5 (k mod 2) - 0.3 k, 1 + 0.3 k, 5 - 0.1 k), so that OGRE rebuilds the
volumes every frame. That script times one block of frames with stencil shadows and one without, once: on
icosphere(8), whose plain frame is ~100 ms of llvmpipe drawing 1.3 M triangles, five such differences
came out as 30.6, 35.6, 6.9, 8.5 and -1.0 ms. Here the two techniques take turns, ``ROUNDS`` blocks each
of the ten lights, every frame timed alone. Each round's difference — the median stencil frame of its
block minus the median plain frame of the block just before — is taken between neighbours in time, so
that the machine's drift cancels and a stray slow frame does not count; the shadow cost is the median
over the rounds, reported with the quartiles of the rounds' differences so that the spread is seen.

Prints one JSON line per icosphere: ``{"triangles", "shadow_cost_ms", "round_quartiles_ms", "plain_ms",
"stencil_ms", "rounds"}`` (``plain_ms``, ``stencil_ms``: the median frames over all rounds). Usage, under
an X server such as Xvfb: ``DISPLAY=:97 .venv-ogre/bin/python bench/ogre_frames.py PEERS_DIR 6 7 8``.
"""
import json
import os
import sys
import time

import numpy as np
import Ogre
import Ogre.Bites as Bites
import Ogre.RTShader as RTS
import trimesh

#: Blocks of the ten lights per technique, taking turns (plain, stencil, plain, ...).
ROUNDS = int(os.environ.get("OGRE_ROUNDS", 20))
WIDTH = HEIGHT = 64  # rasterisation negligible beside the shadow work


def lights():
    return [(2 + 0.5 * (k % 2) - 0.3 * k, 1 + 0.3 * k, 5 - 0.1 * k) for k in range(10)]


def start_ogre():
    """(root, window, shader generator, technique resolver) with the GL3+ render system, as
    ``ogre_perlight.py`` sets them up; the caller keeps the resolver alive (OGRE holds only a pointer)."""
    share = os.path.join(sys.prefix, "share", "OGRE-14.6")
    plugins = os.path.join(os.path.dirname(Ogre.__file__), "OGRE")
    root = Ogre.Root("", "", "")
    root.loadPlugin(os.path.join(plugins, "RenderSystem_GL3Plus"))
    root.setRenderSystem(root.getRenderSystemByName("OpenGL 3+ Rendering Subsystem"))
    root.initialise(False)
    window = root.createRenderWindow("w", WIDTH, HEIGHT, False)
    groups = Ogre.ResourceGroupManager.getSingleton()
    for sub in ("Media/Main", "Media/RTShaderLib"):
        groups.addResourceLocation(os.path.join(share, sub), "FileSystem", Ogre.RGN_INTERNAL)
    RTS.ShaderGenerator.initialize()
    generator = RTS.ShaderGenerator.getSingleton()
    groups.initialiseAllResourceGroups()
    resolver = Bites.SGTechniqueResolverListener(generator)
    Ogre.MaterialManager.getSingleton().addListener(resolver)
    return root, window, generator, resolver


def measure(root, window, generator, make_mesh, subdivisions: int) -> dict:
    scene = root.createSceneManager()
    generator.addSceneManager(scene)
    sphere = trimesh.creation.icosphere(subdivisions)
    sphere.apply_translation([0, 0, 1.5])
    floor = trimesh.creation.box([8, 8, 0.1])
    floor.apply_translation([0, 0, -0.05])
    buffers = Ogre.HardwareBufferManager.getSingleton()
    for i, part in enumerate([sphere, floor]):
        mesh = make_mesh(buffers, f"m{subdivisions}_{i}", np.asarray(part.vertices), np.asarray(part.faces))
        scene.getRootSceneNode().attachObject(scene.createEntity(f"e{subdivisions}_{i}", mesh))
    scene.setAmbientLight(Ogre.ColourValue(0.3, 0.3, 0.3))
    light_node = scene.getRootSceneNode().createChildSceneNode()
    light_node.attachObject(scene.createLight(f"L{subdivisions}"))
    camera = scene.createCamera(f"c{subdivisions}")
    camera.setNearClipDistance(0.05)
    camera_node = scene.getRootSceneNode().createChildSceneNode()
    camera_node.attachObject(camera)
    camera_node.setPosition(Ogre.Vector3(6, -6, 5))
    camera_node.lookAt(Ogre.Vector3(0, 0, 0.5), Ogre.Node.TS_WORLD)
    window.removeAllViewports()
    window.addViewport(camera).setMaterialScheme(RTS.cvar.ShaderGenerator_DEFAULT_SCHEME_NAME)
    techniques = {"plain": Ogre.SHADOWTYPE_NONE, "stencil": Ogre.SHADOWTYPE_STENCIL_MODULATIVE}
    blocks = {name: [] for name in techniques}  # per round, the block's frame times

    def block(name):
        scene.setShadowTechnique(techniques[name])
        times = []
        for position in lights():
            light_node.setPosition(Ogre.Vector3(*position))
            started = time.perf_counter()
            root.renderOneFrame()
            times.append(time.perf_counter() - started)
        return times

    for name in techniques:  # untimed: the first frames compile shaders and size the volumes' buffers
        block(name)
    for _ in range(ROUNDS):
        for name in techniques:
            blocks[name].append(block(name))
    rounds = [1e3 * (np.median(stencil) - np.median(plain))
              for plain, stencil in zip(blocks["plain"], blocks["stencil"])]
    return {"triangles": len(sphere.faces), "shadow_cost_ms": float(np.median(rounds)),
            "round_quartiles_ms": [float(q) for q in np.percentile(rounds, [25, 50, 75])],
            "plain_ms": 1e3 * float(np.median(blocks["plain"])),
            "stencil_ms": 1e3 * float(np.median(blocks["stencil"])), "rounds": ROUNDS}


def main():
    peers, sizes = sys.argv[1], [int(s) for s in sys.argv[2:]] or [6, 7, 8]
    sys.path.insert(0, peers)
    from ogre_render_mesh import make_mesh  # noqa: PLC0415  (found once the peers' folder is on the path)

    root, window, generator, _resolver = start_ogre()
    for subdivisions in sizes:
        print(json.dumps(measure(root, window, generator, make_mesh, subdivisions)), flush=True)


if __name__ == "__main__":
    main()
