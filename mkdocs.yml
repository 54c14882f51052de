site_name: rtlctl
site_description: Upload and verify Return (RTL) parameters, trigger Return and watch it live, fly it offboard when the autopilot cannot.
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Commands:
      - Overview and shared options: commands/index.md
      - status: commands/status.md
      - set-params: commands/set-params.md
      - get-params: commands/get-params.md
      - diff: commands/diff.md
      - rally: commands/rally.md
      - plan: commands/plan.md
      - return: commands/return.md
      - watch: commands/watch.md
      - check: commands/check.md
      - plot: commands/plot.md
      - demo: commands/demo.md
      - sim: commands/sim.md
      - signing: commands/signing.md
  - Guides:
      - Fleets: fleets.md
      - The offboard fallback: fallback.md
      - PX4 notes: px4.md
      - ArduCopter notes: ardupilot.md
      - Terrain under the return: terrain.md
      - MAVLink signing: signing.md
  - Reference:
      - Exit codes and errors: exit-codes.md
      - Output files: output-files.md
      - Pipes, terminals, signals: robustness.md
      - Architecture: architecture.md
      - The vehicle seam and autopilot families: vehicle-seam.md
      - Performance: performance.md
      - Real autopilots in the loop (SITL): sitl.md
      - Performance of Return: performance-return.md
      - PX4 release facts: return-release-facts.md
