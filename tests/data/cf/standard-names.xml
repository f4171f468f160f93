<?xml version="1.0"?>
<!-- The entries of the CF standard name table that phalanx's result files use (the checker
     reads this local subset: CI has no internet). -->
<standard_name_table>
  <version_number>92</version_number>
  <last_modified>2026-12-17T00:00:00Z</last_modified>
  <entry id="time">
    <canonical_units>s</canonical_units>
    <description>Time of the sample.</description>
  </entry>
</standard_name_table>
