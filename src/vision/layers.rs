//! Layer numbers (method.md A.5) and the reference's accuracy metric.

/// Layer of a top face at height `z_mm` above the stage, for cubes of edge
/// `edge_mm`: `z / edge` rounded half up. A cube lying on the stage has its
/// top face at `z = edge`, which is layer 1; a depth error below half an
/// edge still gives the right layer. Heights below half an edge give 0 (the
/// stage itself); negative heights also give 0.
pub fn layer_of(z_mm: f32, edge_mm: f32) -> u32 {
    let k = (z_mm / edge_mm + 0.5).floor();
    if k > 0.0 {
        k as u32
    } else {
        0
    }
}

/// The size of one face, as measured: its largest extent along its own
/// edges at its fused depth, mm, and whether that is only a lower bound
/// (the extent ends at a higher surface that hides the rest of the face).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredSize {
    pub extent_mm: f32,
    pub at_least: bool,
}

/// The edge of a face at height `z_mm`, among the configured `edges_mm`.
///
/// One configured edge: that edge, whatever the face looks like (the cell
/// knows its product). Several: only sizes the height allows (a top face
/// lies at least its own edge above the stage, less `tolerance_mm`), and of
/// those the one nearest the measured extent; when the extent is only a
/// lower bound, the smallest edge not below it (less `tolerance_mm`).
/// Without a measurement, the largest size the height allows. `None` when
/// no edge is configured.
pub fn classify_edge(
    edges_mm: &[f32],
    size: Option<MeasuredSize>,
    z_mm: f32,
    tolerance_mm: f32,
) -> Option<f32> {
    if let [only] = edges_mm {
        return Some(*only);
    }
    let allowed = || {
        edges_mm
            .iter()
            .copied()
            .filter(|&e| e <= z_mm + tolerance_mm)
    };
    let smallest = edges_mm.iter().copied().reduce(f32::min)?;
    let pick = match size {
        None => allowed().reduce(f32::max),
        Some(MeasuredSize {
            extent_mm,
            at_least: true,
        }) => allowed()
            .filter(|&e| e >= extent_mm - tolerance_mm)
            .reduce(f32::min)
            .or_else(|| allowed().reduce(f32::max)),
        Some(MeasuredSize { extent_mm, .. }) => {
            allowed().min_by(|a, b| (a - extent_mm).abs().total_cmp(&(b - extent_mm).abs()))
        }
    };
    // A face lower than every size (a blunder) keeps the smallest.
    Some(pick.unwrap_or(smallest))
}

/// One workpiece of an evaluation: estimated and actual layer, estimated
/// and actual top-face height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayerSample {
    pub estimated_layer: u32,
    pub actual_layer: u32,
    pub z_mm: f32,
    pub true_z_mm: f32,
}

/// Accuracy figures over a set of workpieces.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LayerMetrics {
    pub workpieces: usize,
    /// The reference's accuracy: the mean over workpieces of EL / AL x 100.
    /// It is 100 when every layer is right, but an overestimate can offset
    /// an underestimate, hence also `exact_percent`.
    pub mean_el_over_al_percent: f64,
    /// Share of workpieces whose estimated layer equals the actual one, %.
    pub exact_percent: f64,
    /// Largest |z - true z|, mm.
    pub max_abs_z_error_mm: f64,
}

/// The reference's per-workpiece accuracy A = EL / AL x 100, in percent.
/// `None` for actual layer 0 (nothing to measure against).
pub fn accuracy_percent(estimated_layer: u32, actual_layer: u32) -> Option<f64> {
    (actual_layer > 0).then(|| f64::from(estimated_layer) / f64::from(actual_layer) * 100.0)
}

/// Metrics over `samples`; `None` when there are none. Samples with an
/// actual layer of 0 count as wrong unless estimated 0 too, and are left
/// out of the EL / AL mean (the ratio is undefined there).
pub fn layer_metrics(samples: &[LayerSample]) -> Option<LayerMetrics> {
    if samples.is_empty() {
        return None;
    }
    let ratios: Vec<f64> = samples
        .iter()
        .filter_map(|s| accuracy_percent(s.estimated_layer, s.actual_layer))
        .collect();
    let exact = samples
        .iter()
        .filter(|s| s.estimated_layer == s.actual_layer)
        .count();
    let max_err = samples
        .iter()
        .map(|s| f64::from(s.z_mm - s.true_z_mm).abs())
        .fold(0.0, f64::max);
    Some(LayerMetrics {
        workpieces: samples.len(),
        mean_el_over_al_percent: ratios.iter().sum::<f64>() / ratios.len().max(1) as f64,
        exact_percent: exact as f64 / samples.len() as f64 * 100.0,
        max_abs_z_error_mm: max_err,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_height_rule() {
        assert_eq!(layer_of(10.0, 10.0), 1);
        assert_eq!(layer_of(4.99, 10.0), 0);
        assert_eq!(layer_of(5.0, 10.0), 1, "half a height rounds up");
        assert_eq!(layer_of(14.99, 10.0), 1);
        assert_eq!(layer_of(15.0, 10.0), 2);
        assert_eq!(layer_of(-3.0, 10.0), 0);
    }

    #[test]
    fn reference_5mm_cubes_measured_6_9_16() {
        let measured = [6.0, 9.0, 16.0];
        let truth = [5.0, 10.0, 15.0];
        let samples: Vec<LayerSample> = measured
            .iter()
            .zip(truth)
            .map(|(&z, t)| LayerSample {
                estimated_layer: layer_of(z, 5.0),
                actual_layer: layer_of(t, 5.0),
                z_mm: z,
                true_z_mm: t,
            })
            .collect();
        let layers: Vec<u32> = samples.iter().map(|s| s.estimated_layer).collect();
        assert_eq!(layers, [1, 2, 3]);
        let m = layer_metrics(&samples).unwrap();
        assert_eq!(m.mean_el_over_al_percent, 100.0);
        assert_eq!(m.exact_percent, 100.0);
        assert_eq!(m.max_abs_z_error_mm, 1.0);
    }

    #[test]
    fn reference_10mm_table_1_layers() {
        // Table 1 of the reference: z 22, 12, 12, 21, 31, 10 -> EL 2 1 1 2 3 1.
        let z = [22.0, 12.0, 12.0, 21.0, 31.0, 10.0];
        let el: Vec<u32> = z.iter().map(|&z| layer_of(z, 10.0)).collect();
        assert_eq!(el, [2, 1, 1, 2, 3, 1]);
    }

    #[test]
    fn one_configured_edge_decides_the_size() {
        let small = Some(MeasuredSize {
            extent_mm: 4.0,
            at_least: false,
        });
        // A partly hidden 10 mm face that looks like a 5 mm one is still 10 mm.
        assert_eq!(classify_edge(&[10.0], small, 20.0, 1.5), Some(10.0));
        assert_eq!(layer_of(20.0, 10.0), 2);
        assert_eq!(classify_edge(&[], small, 20.0, 1.5), None);
    }

    #[test]
    fn several_edges_classify_by_metric_extent_and_height() {
        let size = |extent_mm, at_least| {
            Some(MeasuredSize {
                extent_mm,
                at_least,
            })
        };
        let edges = [10.0, 5.0];
        assert_eq!(
            classify_edge(&edges, size(9.6, false), 20.0, 1.5),
            Some(10.0)
        );
        assert_eq!(
            classify_edge(&edges, size(5.3, false), 15.0, 1.5),
            Some(5.0)
        );
        // Half of a 10 mm face hidden under a higher cube: at least 5.2 mm,
        // so 5 mm is the smallest size it may be...
        assert_eq!(classify_edge(&edges, size(5.2, true), 20.0, 1.5), Some(5.0));
        // ... but 7 mm visible and hidden beyond can only be 10 mm.
        assert_eq!(
            classify_edge(&edges, size(7.0, true), 20.0, 1.5),
            Some(10.0)
        );
        // A face 5 mm above the stage cannot be a 10 mm cube's.
        assert_eq!(classify_edge(&edges, size(9.8, false), 5.1, 1.5), Some(5.0));
        assert_eq!(classify_edge(&edges, None, 10.0, 1.5), Some(10.0));
        assert_eq!(classify_edge(&edges, None, 1.0, 1.5), Some(5.0));
    }

    #[test]
    fn a_wrong_layer_shows_in_both_accuracies() {
        let s = |el, al| LayerSample {
            estimated_layer: el,
            actual_layer: al,
            z_mm: 0.0,
            true_z_mm: 0.0,
        };
        // 3/2 and 1/2 average to 100 % although both are wrong.
        let m = layer_metrics(&[s(3, 2), s(1, 2)]).unwrap();
        assert_eq!(m.mean_el_over_al_percent, 100.0);
        assert_eq!(m.exact_percent, 0.0);
        assert_eq!(accuracy_percent(2, 0), None);
        assert!(layer_metrics(&[]).is_none());
    }
}
