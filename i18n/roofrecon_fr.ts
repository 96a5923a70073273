<?xml version="1.0" encoding="utf-8"?>
<!DOCTYPE TS>
<TS version="2.1" language="fr">
  <context>
    <name>RoofRecon</name>
    <message>
      <location filename="../plugin.py" line="50" />
      <source>Reconstruct buildings…</source>
      <translation>Reconstruire les bâtiments…</translation>
    </message>
    <message>
      <location filename="../plugin.py" line="51" />
      <source>Generate synthetic satellite scene…</source>
      <translation>Générer une scène satellite synthétique…</translation>
    </message>
    <message>
      <location filename="../processing/build_models.py" line="47" />
      <source>Roof faces</source>
      <translation>Pans de toit</translation>
    </message>
    <message>
      <location filename="../processing/build_models.py" line="48" />
      <source>Buildings (3D solids)</source>
      <translation>Bâtiments (solides 3D)</translation>
    </message>
    <message>
      <location filename="../processing/build_models.py" line="49" />
      <source>Footprints</source>
      <translation>Emprises</translation>
    </message>
    <message>
      <location filename="../processing/build_models.py" line="51" />
      <source>CityJSON file</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/build_models.py" line="53" />
      <source>OBJ file</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/build_models.py" line="69" />
      <source>Build 3D models</source>
      <translation>Construire les modèles 3D</translation>
    </message>
    <message>
      <location filename="../processing/build_models.py" line="70" />
      <source>Building models</source>
      <translation>Modèles de bâtiments</translation>
    </message>
    <message>
      <location filename="../processing/build_models.py" line="72" />
      <source>Turns fitted roof primitives into 3D building models. Each primitive's points get an alpha-shape outline; the building footprint (the outline of all its points, regularised to its main directions) is split among its primitives so that neighbouring roof faces share their edges, with ridges and valleys on the intersection lines of adjacent planes and step edges (vertical walls) where heights jump. Walls are draped down to the DTM and closed by a floor: one closed solid per building at LoD2.2, plus LoD1.2 (footprint extruded to the median roof height) and LoD1.3 (one block per roof level), which stand in when the roof fit fails. Every building gets a row in BUILDINGS with its status and the reason for a fallback. A hole in a footprint stays a courtyard only where the input shows points of no building in it (ground, a tree; cluster_id -1), as the whole labelled cloud does; a hole where nothing is seen is a void of the matching, and the roof goes on across it. OUTLINES (optional, e.g. cadastre footprints or the building mask as polygons) replace the outlines traced from the points; an outline without points gets a 'failed' row. PRIMITIVES is the layer written by 'Fit roof primitives'; without it, planes, cylinders and spheres are re-fitted by least squares to the points of each primitive_id.</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/build_models.py" line="89" />
      <source>Labelled points (with cluster_id and primitive_id)</source>
      <translation>Points étiquetés (avec cluster_id et primitive_id)</translation>
    </message>
    <message>
      <location filename="../processing/build_models.py" line="91" />
      <source>Roof primitives</source>
      <translation>Primitives de toit</translation>
    </message>
    <message>
      <location filename="../processing/build_models.py" line="92" />
      <source>DTM</source>
      <translation>MNT</translation>
    </message>
    <message>
      <location filename="../processing/build_models.py" line="94" />
      <source>Building outlines (optional: cadastre or mask polygons used as footprints)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/build_models.py" line="97" />
      <source>Alpha-shape radius (m, 0 = from the point spacing)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/build_models.py" line="107" />
      <source>The points have no cluster_id and primitive_id: run 'Extract building points' and 'Fit roof primitives' first</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/build_models.py" line="169" />
      <source>{} primitives not in the layer were re-fitted to their points</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/build_models.py" line="215" />
      <source>{} buildings: {} LoD2.2, {} fallback, {} failed; {} roof faces</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/build_models.py" line="219" />
      <source>building {}: {} ({})</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="137" />
      <source>Canceled: no output was written</source>
      <translation>Annulé : aucune sortie n'a été écrite</translation>
    </message>
    <message>
      <location filename="../processing/common.py" line="150" />
      <source>Unfinished outputs removed: {}</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="184" />
      <source>Point cloud (LAS/LAZ/PLY/XYZ)</source>
      <translation>Nuage de points (LAS/LAZ/PLY/XYZ)</translation>
    </message>
    <message>
      <location filename="../processing/common.py" line="197" />
      <source>CRS of the points (only used when the file has none)</source>
      <translation>SCR des points (utilisé seulement si le fichier n'en a pas)</translation>
    </message>
    <message>
      <location filename="../processing/common.py" line="200" />
      <source>Output point cloud</source>
      <translation>Nuage de points en sortie</translation>
    </message>
    <message>
      <location filename="../processing/common.py" line="209" />
      <source>Roof shape views per cluster (each turned about z; 4: more accurate, about 3x slower)</source>
      <translation>Vues par groupe pour la forme des toits (chacune tournée autour de z ; 4 : plus précis, environ 3 fois plus lent)</translation>
    </message>
    <message>
      <location filename="../processing/common.py" line="216" />
      <source>Random seed</source>
      <translation>Graine aléatoire</translation>
    </message>
    <message>
      <location filename="../processing/common.py" line="231" />
      <source>No point cloud given</source>
      <translation>Aucun nuage de points fourni</translation>
    </message>
    <message>
      <location filename="../processing/common.py" line="239" />
      <source>Layer '{}' is not a point cloud layer</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="257" />
      <source>Layer '{}' ({})</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="260" />
      <source>{} is a virtual point cloud (.vpc) of many tiles: run 'Reconstruct tiles' (roofrecon:reconstructtiles) on it, or give one of its tiles</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="264" />
      <source>{} is an Entwine (EPT) point cloud, a folder of tiles that cannot be read as one file: give the LAS/LAZ/COPC file it was made from, or export the layer to LAZ first</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="268" />
      <source>{} is not a local file: RoofRecon reads point clouds from files on this computer; download it first</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="272" />
      <source>Point cloud file not found: {}</source>
      <translation>Fichier de nuage de points introuvable : {}</translation>
    </message>
    <message>
      <location filename="../processing/common.py" line="298" />
      <source>{} stray points far from the rest of {} dropped (e.g. at 0, 0)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="336" />
      <source>The {} is in {} but the points are in {}; reproject it first (Raster &gt; Projections &gt; Warp)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="354" />
      <source>The {} covers {} but the points lie in {}: none of them is on it; give the {} of these points</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="358" />
      <source>The {} ({}) covers only {} of the {} points ({})</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="366" />
      <source>No building points: the mask selects 0 of {} points (no cell &gt; 0 under them); give the building mask of these points, or leave the mask empty to derive one from the points</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="408" />
      <source>{} ({}): {} is not an allowed file type; use one of {}</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="412" />
      <source>{} ({}): {}</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="420" />
      <source> in the folder {}</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="421" />
      <source>Cannot write {}{}: {}; no output was written</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="422" />
      <source>an output</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/common.py" line="467" />
      <source>Out of memory; process a smaller tile</source>
      <translation>Mémoire insuffisante ; traitez une dalle plus petite</translation>
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="41" />
      <source>Evaluate reconstruction</source>
      <translation>Évaluer la reconstruction</translation>
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="42" />
      <source>Evaluation</source>
      <translation>Évaluation</translation>
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="44" />
      <source>Scores a reconstruction against a reference DSM, DTM and building mask (e.g. from airborne lidar, as CORE3D supplies it), as in the paper's section 5 and Bosch et al. 2017: 2D and 3D completeness, correctness and IoU, the height error (68th percentile of |dDSM|), per-building matching at IoU 0.5, and per-point roof-shape accuracy when a point cloud with truth and predicted roof_shape is given. The test is the BUILDINGS layer (rendered on the reference grid) or a test DSM with its mask. ALIGN first searches the XY shift (up to the maximum shift) and the median Z offset that fit the reference best. Writes a table, a JSON file and an HTML report with error maps.</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="56" />
      <source>Reference DSM</source>
      <translation>MNS de référence</translation>
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="56" />
      <source>Reference DTM</source>
      <translation>MNT de référence</translation>
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="56" />
      <source>Reference building mask</source>
      <translation>Masque des bâtiments de référence</translation>
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="58" />
      <source>Building models to evaluate</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="60" />
      <source>Building id field</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="62" />
      <source>Test DSM (instead of building models)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="64" />
      <source>Test building mask (with the test DSM)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="65" />
      <source>Points with true and predicted roof_shape</source>
      <translation>Points avec roof_shape réel et prédit</translation>
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="68" />
      <source>Dimension with the true roof shape</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="69" />
      <source>Align XY and Z first</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="71" />
      <source>Maximum alignment shift (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="74" />
      <source>Evaluation table</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="76" />
      <source>Scores (JSON)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="78" />
      <source>Evaluation report</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="129" />
      <source>Give the building models or a test DSM to evaluate</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="133" />
      <source>No test mask: buildings are cells {} m above the DTM</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/evaluate.py" line="145" />
      <source>No roof-shape accuracy: the points lack {}</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="38" />
      <source>Extract building points</source>
      <translation>Extraire les points des bâtiments</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="39" />
      <source>Point cloud preparation</source>
      <translation>Préparation du nuage de points</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="41" />
      <source>Building points are the points inside the building mask (any cell value &gt; 0) and at least the minimum height above the DTM; they get class 6 and are split into buildings by Euclidean cluster extraction (points closer than the tolerance are linked; clusters outside the size limits get cluster_id -1); smooth, non-green points above the minimum height just outside the mask (a shifted or eroded mask cuts roof edges off) join the nearest building up to the growth distance, unless they lie more than 2 m below the roof beside them (walls, ground smeared up). A given mask is first moved onto the points (the translation, up to the alignment distance, that puts the most high and the fewest low points inside it: map footprints are offset from satellite clouds by their geolocation error), and buildings it misses are added: regions of a mask derived from the points (see below) at least 2 m from every mapped building, at least 20 m2 and smooth as a whole; tree crowns the mask covers are dropped: patches of green points at least 4 m2 and rough as a whole, on buildings not green as a whole. Without a mask, one is derived as Danesfield's height segmentation did: cells above the minimum height whose points are smooth (trees are rough and green), grown from seeds above the seed height, small and thin regions dropped; it can be saved as a GeoTIFF. Optional output: a concave-hull footprint per cluster with its point count and heights above the DTM.</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="61" />
      <source>Building mask (empty: derive one from the points)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="63" />
      <source>Minimum height above the DTM (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="65" />
      <source>Cluster tolerance (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="66" />
      <source>Minimum points per cluster</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="67" />
      <source>Maximum points per cluster</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="69" />
      <source>Seed height of a derived mask (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="71" />
      <source>Cell size of a derived mask (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="73" />
      <source>Grow clusters beyond the mask edge by up to (m; 0: off)</source>
      <translation>Étendre les groupes au-delà du bord du masque jusqu'à (m ; 0 : non)</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="75" />
      <source>Align the mask to the points by up to (m; 0: off)</source>
      <translation>Aligner le masque sur les points jusqu'à (m ; 0 : non)</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="78" />
      <source>Add buildings the mask misses, found from the points</source>
      <translation>Ajouter les bâtiments absents du masque, trouvés dans les points</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="80" />
      <source>Drop tree crowns the mask covers (compact rough green patches)</source>
      <translation>Retirer les houppiers couverts par le masque (taches vertes, compactes et rugueuses)</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="81" />
      <source>Points with building class and cluster_id</source>
      <translation>Points avec classe bâtiment et cluster_id</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="83" />
      <source>Cluster footprints</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="85" />
      <source>Derived building mask</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="91" />
      <source>A DTM is required: run 'Ground filter and DTM' first</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="116" />
      <source>Building mask moved by {:.2f}, {:.2f} m onto the points</source>
      <translation>Masque de bâti déplacé de {:.2f}, {:.2f} m sur les points</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="118" />
      <source>{} points of buildings the mask misses added</source>
      <translation>{} points de bâtiments absents du masque ajoutés</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="119" />
      <source>{} points of tree crowns on mapped buildings dropped</source>
      <translation>{} points de houppiers sur des bâtiments du masque retirés</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="121" />
      <source>{} points beyond the mask edge joined their building</source>
      <translation>{} points au-delà du bord du masque rattachés à leur bâtiment</translation>
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="129" />
      <source>{} building points, {} clusters</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="155" />
      <source>No building found above the DTM: {} of {} points are at least {:.1f} m above it (the highest {:.1f} m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="158" />
      <source>; the mask selects {} of them</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/extract_buildings.py" line="160" />
      <source>; the output has no cluster</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="61" />
      <source>Fit roof primitives</source>
      <translation>Ajuster les primitives de toit</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="64" />
      <source>Fits roof primitives per building to points labelled with cluster_id and roof_shape (the paper's section 4): flat and sloped points get planes by multi-cue hierarchical RANSAC (score weighted by point-plane distance, normal and colour agreement, fitted coarse to fine on a median-height point pyramid, each plane checked for connectedness); cylindrical and spherical points get cylinders and spheres by RANSAC, and what those reject is fitted with planes. Curved against planar is decided on evidence, with the network as the prior: a sphere whose points do not cover a disc in plan (a rounded hip or gable) and a cylinder the network doubts (mean roof_shape_prob under 0.6) whose points planes mostly hold become those planes, and their points' roof_shape becomes sloped or flat; the evidence is in each primitive's 'evidence' field. Outputs the points with primitive_id and one row per primitive (parameters, slope, azimuth, RMSE, inlier count, pyramid level; geometry: convex hull of its points). METHOD also offers the baselines the paper compares with. The defaults suit satellite clouds after 'Smooth and fill roofs'; for unsmoothed clouds use a threshold of about 0.8 m (distance sigma 0.5 m, MSE 0.25 m²). With 'Adapt thresholds to the measured roof noise' (on by default) the roofs' noise is measured (spread about the dominant plane of 12 m roof patches): below 0.06 m the threshold, distance sigma and MSE are scaled down with it, to 0.3 times at most (airborne lidar gets about 0.15 m, so dormers and chimneys become primitives of their own); above 0.12 m (roofs bent by a wide matching window and correlated noise) they are scaled up, to 2 times at most. Same seed, same result.</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="85" />
      <source>Labelled building points with cluster_id and roof_shape (LAS/LAZ)</source>
      <translation>Points de bâtiments étiquetés avec cluster_id et roof_shape (LAS/LAZ)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="86" />
      <source>Method</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="87" />
      <source>Multi-cue hierarchical RANSAC (the paper)</source>
      <translation>RANSAC hiérarchique multi-indices (l'article)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="87" />
      <source>Multi-cue RANSAC, level 0 only</source>
      <translation>RANSAC multi-indices, niveau 0 seulement</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="87" />
      <source>Plain iterative RANSAC</source>
      <translation>RANSAC itératif simple</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="87" />
      <source>Region growing on normals, loose thresholds</source>
      <translation>Croissance de régions sur les normales, seuils larges</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="87" />
      <source>Region growing on normals, strict thresholds</source>
      <translation>Croissance de régions sur les normales, seuils stricts</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Inlier distance threshold (m)</source>
      <translation>Seuil de distance des inliers (m)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Distance weight sigma (m)</source>
      <translation>Sigma du poids de distance (m)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Normal weight sigma</source>
      <translation>Sigma du poids des normales</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Colour weight sigma (colours 0-1)</source>
      <translation>Sigma du poids des couleurs (couleurs 0-1)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Maximum plane MSE (m²)</source>
      <translation>EQM maximale du plan (m²)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Hypotheses per primitive (at most)</source>
      <translation>Hypothèses par primitive (au plus)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Minimum points per roof primitive</source>
      <translation>Points minimum par primitive de toit</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Pyramid levels</source>
      <translation>Niveaux de la pyramide</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Pyramid cell on level 0 (m)</source>
      <translation>Cellule de la pyramide au niveau 0 (m)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Minimum cylinder/sphere radius (m)</source>
      <translation>Rayon minimal de cylindre/sphère (m)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Maximum cylinder/sphere radius (m)</source>
      <translation>Rayon maximal de cylindre/sphère (m)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="91" />
      <source>Time limit per building (s)</source>
      <translation>Limite de temps par bâtiment (s)</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="94" />
      <source>Adapt thresholds to the measured roof noise</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="96" />
      <source>Points with primitive_id</source>
      <translation>Points avec primitive_id</translation>
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="103" />
      <source>The points have no {} dimension: run '{}' first</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="110" />
      <source>The minimum radius is larger than the maximum radius</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/fit_primitives.py" line="119" />
      <source>{:.1f} % of the labelled points fitted</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="23" />
      <source>Generate synthetic satellite scene</source>
      <translation>Générer une scène satellite synthétique</translation>
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="24" />
      <source>Demo data</source>
      <translation>Données de démonstration</translation>
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="26" />
      <source>Writes a synthetic tile that looks like a point cloud made from multi-view satellite images (correlated height noise, voids, smeared edges, almost no walls, RGB by material) with buildings of every roof kind (flat, shed, gable, hip, multi-plane, barrel vault, dome), trees and sloped terrain; an input building mask with realistic errors; and the ground truth: reference DSM, DTM and building mask rasters, per-point roof shape labels (extra dimension truth_roof_shape) and the true building outlines. Use it to try the plugin without data; the same seed always gives the same scene. The noise model names how the stereo pipeline behaves: legacy (the default: 0.4 m noise, mostly white), sharp (fine matching window, 7 points/m²), rough (0.25 m white noise, 3.5 points/m²), smooth (wide matching window rounding ridges and eaves, 0.35 m correlated noise, 4.8 points/m², 8 % voids), pleiades (calibrated to a Pleiades stereo cloud, 3.8 points/m²), sparse_shadowed and oblique_walls (facades seen). Density and noise, when set, override the model's. The scene kind restricts the roof kinds: residential, downtown, stadium, domes, or mixed (all).</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="50" />
      <source>Tile size (m)</source>
      <translation>Taille de la dalle (m)</translation>
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="53" />
      <source>Noise model (stereo pipeline)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="56" />
      <source>Scene kind</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="58" />
      <source>Point density (points per m²; empty: the noise model's)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="61" />
      <source>Height noise RMS (m; empty: the noise model's)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="64" />
      <source>Output folder</source>
      <translation>Dossier de sortie</translation>
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="65" />
      <source>Points (LAZ)</source>
      <translation>Points (LAZ)</translation>
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="66" />
      <source>Building mask</source>
      <translation>Masque des bâtiments</translation>
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="70" />
      <source>Reference buildings</source>
      <translation>Bâtiments de référence</translation>
    </message>
    <message>
      <location filename="../processing/generate_scene.py" line="87" />
      <source>{} points, {} buildings</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="29" />
      <source>Ground filter and DTM</source>
      <translation>Filtre du sol et MNT</translation>
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="32" />
      <source>Separates ground from everything above it with the Cloth Simulation Filter (Zhang et al. 2016): the cloud is turned upside down and a cloth of the given resolution and rigidness settles on it; points within the class threshold of the cloth are ground (class 2). Noisy satellite clouds are thinned to a low point per cell before the cloth is dropped. Writes the classified points and a DTM GeoTIFF (mean ground height per cell, voids under buildings filled by interpolation, same CRS as the points). Rigidness: 1 steep terrain, 2 relief, 3 flat city. With a building mask, ground points inside it (low roofs on a slope that the cloth took for ground) stay out of the DTM, which is interpolated under the buildings from the ground around them; so do the ground points within 2 m of it, where stereo matching smears roof edges into the ground.</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="45" />
      <source>Cloth resolution (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="48" />
      <source>Cloth rigidness</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="49" />
      <source>1: steep slopes</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="49" />
      <source>2: relief</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="49" />
      <source>3: flat terrain</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="51" />
      <source>Class threshold: largest height of a ground point above the cloth (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="54" />
      <source>Slope smoothing (post-processing on steep slopes)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="56" />
      <source>Maximum cloth iterations</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="59" />
      <source>DTM cell size (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="61" />
      <source>Points with ground classified</source>
      <translation>Points avec le sol classé</translation>
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="63" />
      <source>Building mask (optional: no ground inside it for the DTM)</source>
      <translation>Masque du bâti (facultatif : aucun sol à l'intérieur pour le MNT)</translation>
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="70" />
      <source>building mask</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/ground_filter.py" line="91" />
      <source>{} of {} points are ground</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/provider.py" line="42" />
      <source>RoofRecon: 3D buildings from satellite point clouds</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="57" />
      <source>Some buildings have no Z: they render at height 0</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="72" />
      <source>The building layer holds no polygons: empty DSM and mask</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="79" />
      <source>Rasterize building models</source>
      <translation>Rastériser les modèles de bâtiments</translation>
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="82" />
      <source>Renders 3D building solids (the BUILDINGS layer of 'Build building models', or any PolygonZ/MultiPolygonZ faces) to a DSM and a building mask on the grid of a reference raster, the way the paper renders its models for evaluation: each cell takes the highest roof above its centre. Cells without a model take the DTM when one is given, else nodata.</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="89" />
      <source>Building models (3D polygons)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="92" />
      <source>Grid of this raster</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="94" />
      <source>DTM for cells without a model</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="95" />
      <source>Model DSM</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="96" />
      <source>Model building mask</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="98" />
      <source>Model building ids</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/rasterize_models.py" line="110" />
      <source>{} buildings over {} cells</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct.py" line="26" />
      <source>Reconstruct buildings</source>
      <translation>Reconstruire les bâtiments</translation>
    </message>
    <message>
      <location filename="../processing/reconstruct.py" line="27" />
      <source>Pipeline</source>
      <translation>Chaîne complète</translation>
    </message>
    <message>
      <location filename="../processing/reconstruct.py" line="29" />
      <source>The whole RoofRecon pipeline in one run: ground filter and DTM (cloth simulation), building points and clusters (from the building mask, or a mask derived from the points when none is given), smoothing and hole filling, per-point roof shape segmentation by the shipped (or given) network, multi-cue hierarchical RANSAC for planar roofs and RANSAC for curved ones, and closed 3D building models. The stages run in memory, one after the other, and the outputs are written at the end, so a failed or canceled run leaves none of them. WORKERS (advanced) spreads smoothing, primitives and models of a large cloud over that many Dask worker processes, with the same result as one; on a 2-core machine they cost more than they save, so the default is one process (for many tiles, use 'Reconstruct tiles'). Each stage runs with its defaults; run the stage algorithms one by one (or edit the shipped Graphical Modeler model) to tune them.</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct.py" line="45" />
      <source>Smooth and fill roofs</source>
      <translation>Lisser et combler les toits</translation>
    </message>
    <message>
      <location filename="../processing/reconstruct.py" line="47" />
      <source>Roof shape model (.pt; empty: the shipped model)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct.py" line="52" />
      <source>Worker processes for the per-building stages (1: this process; 0: one per CPU core)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct.py" line="57" />
      <source>Labelled points</source>
      <translation>Points étiquetés</translation>
    </message>
    <message>
      <location filename="../processing/reconstruct.py" line="84" />
      <source>No building found: {} of {} points are building points (above the DTM{})</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct.py" line="86" />
      <source> and in the mask</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="41" />
      <source>Reconstruct tiles</source>
      <translation>Reconstruire des tuiles</translation>
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="44" />
      <source>'Reconstruct buildings' over many point cloud tiles (LAS/LAZ/COPC files, folders of them, or a .vpc virtual point cloud) as one seamless result: each tile is reconstructed with the points of its neighbours within the buffer, and keeps the buildings whose footprint centroid lies in it, so every building appears once, whole, whatever the tile edges. The mask's shift onto the points, the roughness that tells roofs from trees and the ground's cloth tiles are set once for the whole mosaic, so a building does not change with the tile it is seen from. Tiles run on a Dask cluster: by default one worker process per CPU core of this machine, or the workers of the scheduler given (tcp://host:8786; they must read the tiles at the same paths). Each finished tile is kept in the results folder: a re-run after a crash or a cancel does only the rest. A tile that fails is listed in the summary with its reason; the others still finish.</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="59" />
      <source>Point cloud tiles (LAS/LAZ/COPC files, folders, or a .vpc)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="61" />
      <source>CRS of the tiles (only used when their headers have none)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="63" />
      <source>Building mask covering the tiles (GeoTIFF or VRT; empty: derive one)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="66" />
      <source>Buffer of neighbours' points read around each tile (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="74" />
      <source>Dask scheduler address (empty: a cluster of this machine's cores)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="76" />
      <source>Worker processes of this machine (0: one per CPU core; 1: no cluster)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="82" />
      <source>Folder of the finished tiles (kept: a re-run does only the rest)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="84" />
      <source>Tiles summary</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="100" />
      <source>The tiles have no CRS in their headers: set 'CRS of the tiles'</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="101" />
      <source>The tiles</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="107" />
      <source>{} tiles; the mosaic's constants from the tiles nearest its centre</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="117" />
      <source>Mask shift {:.2f}, {:.2f} m; roof/foliage roughness split {:.3f} m</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="131" />
      <source>Every tile failed; the first: {}</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/reconstruct_tiles.py" line="140" />
      <source>{} tiles: {} done, {} kept from an earlier run, {} failed; {} buildings; {:.0f} s of tile work</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="28" />
      <source>Roof shape segmentation needs PyTorch, which is not installed in QGIS's Python: run `pip install torch` in it (or install the OS package, e.g. python3-torch)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="63" />
      <source>Segment roof shapes</source>
      <translation>Segmenter les formes de toit</translation>
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="64" />
      <source>Roof shape</source>
      <translation>Forme de toit</translation>
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="66" />
      <source>Labels every point of every building cluster (cluster_id &gt;= 0) with its roof shape: 0 flat, 1 sloped, 2 cylindrical, 3 spherical (extra dimensions roof_shape and roof_shape_prob; 255 for points outside clusters and for clusters too small or degenerate to carry a roof). A PointNet-style network trained on synthesized roofs (the paper's section 3) runs on overlapping tiles of each cluster and averages their votes, so large buildings are covered whole. VIEWS (advanced): the votes of more views of each cluster, turned about z, thinned and tiled anew, are averaged too (4 views: about 1.5 points more accurate on synthetic scenes, about 3 times slower). MODEL: weights made by 'Train roof shape model' (default: the shipped model). FOOTPRINTS: optional cluster footprints; the output footprints get each building's majority shape.</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="77" />
      <source>Building points with cluster_id (LAS/LAZ)</source>
      <translation>Points de bâtiments avec cluster_id (LAS/LAZ)</translation>
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="84" />
      <source>Cluster id field of the footprints</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="88" />
      <source>Points with roof shapes</source>
      <translation>Points avec formes de toit</translation>
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="90" />
      <source>Footprints with roof shapes</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="100" />
      <source>The points have no cluster_id dimension: run 'Extract building points' first</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="103" />
      <source>No building points: all {} points have cluster_id -1; every point gets roof_shape 255</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="116" />
      <source>Labelled points: </source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/segment_roof_shapes.py" line="132" />
      <source>The footprints have no field '{}'</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="27" />
      <source>The paper's pre-processing of building points (those with cluster_id &gt;= 0, or class 6 without clusters): moving least squares smoothing (a polynomial z = f(x, y) fitted to the neighbours within the radius), then median filtering of heights. Neighbourhoods stay inside a cluster and a height band, so walls, lower roofs and ground are not smeared into a roof. Hole filling triangulates each building's points and fills triangles larger than the threshold with points on a fixed grid (flagged synthetic in the LAS file); voids open to the outline or wider than the longest edge (courtyards, gaps between buildings) stay open. Other points pass unchanged.</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="36" />
      <source>Building points (cluster_id or class 6)</source>
      <translation>Points de bâtiments (cluster_id ou classe 6)</translation>
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="38" />
      <source>MLS radius (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="39" />
      <source>MLS polynomial order</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="40" />
      <source>Median filter radius (m, 0: off)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="42" />
      <source>Height band of a neighbourhood (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="44" />
      <source>Fill holes</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="45" />
      <source>Fill triangles larger than (m²)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="47" />
      <source>Grid step of the filling points (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="49" />
      <source>Longest triangle edge inside a building (m)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="51" />
      <source>Smoothed and filled points</source>
      <translation>Points lissés et complétés</translation>
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="61" />
      <source>No building points: all {} points have cluster_id -1 ('Extract building points' found no building in this cloud)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="65" />
      <source>No building points: the {} points have no cluster_id dimension and none has class 6 (building); run 'Extract building points' first</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/smooth_fill.py" line="89" />
      <source>{} roof points smoothed, {} points added in holes</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/synthesize_roofs.py" line="34" />
      <source>Synthesize training roofs</source>
      <translation>Synthétiser des toits d'entraînement</translation>
    </message>
    <message>
      <location filename="../processing/synthesize_roofs.py" line="37" />
      <source>Writes labelled complex roofs (1 to 3 simple roofs each) for training the roof shape model. Realistic: flat roof patches with satellite-stereo noise (and the flat clusters of POINTS, if given: roofs you picked as flat) are bent into cylinders and spheres, z' = z - h0 + g(x, y), keeping their own noise, or tilted into sloped planes; flat roofs keep HVAC boxes and parapets; trees and smeared edges are added. Standard: the paper's baseline, ideal shapes plus Gaussian noise. Each roof is a cluster (cluster_id) with its label in truth_roof_shape (0 flat, 1 sloped, 2 cylindrical, 3 spherical).</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/synthesize_roofs.py" line="46" />
      <source>Flat roofs to bend (clusters with cluster_id; optional)</source>
      <translation>Toits plats à courber (groupes avec cluster_id ; facultatif)</translation>
    </message>
    <message>
      <location filename="../processing/synthesize_roofs.py" line="49" />
      <source>Number of roofs</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/synthesize_roofs.py" line="51" />
      <source>Roof source</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/synthesize_roofs.py" line="53" />
      <source>Points per roof (at most)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/synthesize_roofs.py" line="56" />
      <source>Training roofs</source>
      <translation>Toits d'entraînement</translation>
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="30" />
      <source>Train roof shape model</source>
      <translation>Entraîner le modèle de forme de toit</translation>
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="33" />
      <source>Trains the per-point roof shape network as the paper did (Adam, learning rate 0.001 times 0.7 every 20,000 steps, batch 32, cross-entropy, rotation/scaling/translation augmentation) and writes a .pt weights file with a .json description beside it, for 'Segment roof shapes'. Training roofs: POINTS with cluster_id and a label dimension (0 flat, 1 sloped, 2 cylindrical, 3 spherical; e.g. the output of 'Synthesize training roofs' or your own labelled roofs), or, without POINTS, roofs synthesized here. INITIAL_MODEL fine-tunes existing weights. AVERAGE_LAST (advanced) writes the average of the weights of the last N epochs instead of the best epoch's: steadier on data unlike the training roofs (the shipped model averages 10 of 20).</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="43" />
      <source>Labelled training roofs (optional)</source>
      <translation>Toits d'entraînement étiquetés (facultatif)</translation>
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="45" />
      <source>Label dimension</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="47" />
      <source>Roofs to synthesize (without POINTS)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="49" />
      <source>Synthesized roof source</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="52" />
      <source>Epochs</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="54" />
      <source>Batch size</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="56" />
      <source>Learning rate</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="59" />
      <source>Learning rate decay factor</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="62" />
      <source>Decay every (steps)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="64" />
      <source>Share of roofs kept for validation</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="67" />
      <source>Model to fine-tune (optional)</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="70" />
      <source>Average the weights of the last N epochs (0: keep the best epoch)</source>
      <translation>Moyenne des poids des N dernières époques (0 : garder la meilleure époque)</translation>
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="76" />
      <source>Roof shape model</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="77" />
      <source>Validation accuracy</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="95" />
      <source>The training points have no '{}' dimension</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="109" />
      <source>Need at least 2 training roofs, found {}</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../processing/train_roof_shape.py" line="114" />
      <source>{} training and {} validation roofs</source>
      <translation type="unfinished" />
    </message>
    <message>
      <location filename="../ui/dependency_dialog.py" line="21" />
      <source>Missing Python packages: {}. {}</source>
      <translation>Paquets Python manquants : {}. {}</translation>
    </message>
  </context>
</TS>
