"""The interactive report: one self-contained HTML page (report.html) per output set.

Above every product it draws (plans, visibility maps, the closed loop, the
experiments): it reads their folders' files and reuses their readers and
summaries, so the page says what the console said. :mod:`~geotrack.report.page`
writes the page (:func:`~geotrack.report.page.write_report`);
:mod:`~geotrack.report.data` assembles what it shows, from
:mod:`~geotrack.report.folder` (what a folder holds),
:mod:`~geotrack.report.scene` (buildings and ground of a World),
:mod:`~geotrack.report.images` (rasters as inline images),
:mod:`~geotrack.report.plan_layers` (a plan's orbits, samples and map),
:mod:`~geotrack.report.tracks` (flown tracks, decimated, with their lines of
sight) and :mod:`~geotrack.report.tables` (the markdown summaries as tables).
"""
