//! Engine geometry, injector and fuel data of the two virtual engines (thesis Table 3.1).

use serde::{Deserialize, Serialize};

use crate::meta::EngineMeta;
use crate::spec::{SpecError, check, in_range};

/// Geometry, injector and fuel constants the combustion model needs. SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngineGeometry {
    /// Cylinder bore [m].
    pub bore: f64,
    /// Stroke S [m].
    pub stroke: f64,
    /// Connecting-rod length (centre to centre) [m].
    pub con_rod: f64,
    /// Geometric compression ratio r_c [-].
    pub compression_ratio: f64,
    /// Number of cylinders [-].
    pub cylinders: u32,
    /// Injector holes per cylinder [-].
    pub nozzle_holes: u32,
    /// Nozzle hole diameter [m].
    pub nozzle_diameter: f64,
    /// Discharge coefficient of a nozzle hole C_d (injected mass flow) [-].
    pub nozzle_discharge: f64,
    /// Cetane number of the fuel [-] (Hardenberg-Hase activation energy).
    pub cetane_number: f64,
    /// Lower heating value H_l [J/kg].
    pub lower_heating_value: f64,
    /// Stoichiometric air/fuel ratio sigma_0 [-].
    pub stoich_afr: f64,
    /// Polytropic exponent of compression and of the single-zone trace n_c [-] (6.1: about 1.35;
    /// it stands in for wall heat losses).
    pub polytropic_exponent: f64,
}

impl EngineGeometry {
    /// The geometry of an engine given by its metadata (docs/data-format.md): bore from the
    /// displacement and stroke, con rod 1.63 strokes, 8 nozzle holes of 0.12 mm scaled with the
    /// square root of the cylinder displacement (hole area with the fuel per cycle), C_d 0.75,
    /// cetane number 52, n_c 1.35 [assumed: a typical common-rail injector and EN 590 fuel; the
    /// light-duty values fit the OM642 class, 83.0 x 92.0 mm, mvem-anchors 4.1].
    pub fn from_meta(meta: &EngineMeta) -> Self {
        let v_cyl = meta.displacement / meta.cylinders as f64;
        EngineGeometry {
            bore: (4.0 * v_cyl / (std::f64::consts::PI * meta.stroke)).sqrt(),
            stroke: meta.stroke,
            con_rod: 1.63 * meta.stroke,
            compression_ratio: meta.compression_ratio,
            cylinders: meta.cylinders,
            nozzle_holes: 8,
            nozzle_diameter: 0.12e-3 * (v_cyl / 0.4978e-3).sqrt(),
            nozzle_discharge: 0.75,
            cetane_number: 52.0,
            lower_heating_value: meta.lower_heating_value,
            stoich_afr: meta.stoich_afr,
            polytropic_exponent: 1.35,
        }
    }

    /// Light-duty 3.0 l six-cylinder (Table 3.1: 440 Nm, 140 kW) of [`EngineMeta::light_duty`]:
    /// 83.0 x 92.0 mm (OM642), r_c 17, con rod 150 mm, 8 holes of 0.12 mm.
    pub fn light_duty() -> Self {
        Self::from_meta(&EngineMeta::light_duty())
    }

    /// Heavy-duty 6.5 l six-cylinder (Table 3.1: 950 Nm, 194 kW) of [`EngineMeta::heavy_duty`]:
    /// 105 x 124 mm [assumed, 6.44 l], r_c 17.2, con rod 202 mm, 8 holes of 0.176 mm.
    pub fn heavy_duty() -> Self {
        Self::from_meta(&EngineMeta::heavy_duty())
    }

    /// Refuses a geometry that makes the correlations meaningless; `field` is the JSON path of
    /// this struct (e.g. `params.engine.geometry`).
    pub fn validate(&self, field: &str) -> Result<(), SpecError> {
        let f = |name: &str| format!("{field}.{name}");
        in_range(self.bore, 0.03, 0.5, &f("bore"))?;
        in_range(self.stroke, 0.03, 0.6, &f("stroke"))?;
        check(
            self.con_rod > 0.5 * self.stroke * 1.5,
            &f("con_rod"),
            || {
                format!(
                    "must exceed 1.5 crank radii ({} m), got {}",
                    0.75 * self.stroke,
                    self.con_rod
                )
            },
        )?;
        in_range(self.compression_ratio, 8.0, 25.0, &f("compression_ratio"))?;
        in_range(self.cylinders, 1, 24, &f("cylinders"))?;
        in_range(self.nozzle_holes, 1, 20, &f("nozzle_holes"))?;
        in_range(self.nozzle_diameter, 0.03e-3, 0.5e-3, &f("nozzle_diameter"))?;
        in_range(self.nozzle_discharge, 0.3, 1.0, &f("nozzle_discharge"))?;
        in_range(self.cetane_number, 30.0, 80.0, &f("cetane_number"))?;
        in_range(
            self.lower_heating_value,
            30e6,
            50e6,
            &f("lower_heating_value"),
        )?;
        in_range(self.stoich_afr, 10.0, 20.0, &f("stoich_afr"))?;
        in_range(
            self.polytropic_exponent,
            1.2,
            1.4,
            &f("polytropic_exponent"),
        )
    }

    /// Displaced volume of one cylinder [m^3].
    pub fn cylinder_displacement(&self) -> f64 {
        std::f64::consts::PI / 4.0 * self.bore * self.bore * self.stroke
    }

    /// Total displaced volume V_d [m^3].
    pub fn displacement(&self) -> f64 {
        self.cylinder_displacement() * self.cylinders as f64
    }

    /// Clearance (TDC) volume V_c = V_d,cyl / (r_c - 1) [m^3].
    pub fn clearance_volume(&self) -> f64 {
        self.cylinder_displacement() / (self.compression_ratio - 1.0)
    }

    /// Cylinder volume at crank angle `phi` [deg CA aTDC] by the slider-crank law
    /// V = V_c + V_d/2 (1 + R - cos phi - sqrt(R^2 - sin^2 phi)), R = con rod / crank radius [m^3].
    pub fn volume(&self, phi: f64) -> f64 {
        let (s, c) = phi.to_radians().sin_cos();
        self.volume_at(s, c)
    }

    /// [`Self::volume`] from the sine and cosine of the crank angle [m^3].
    pub fn volume_at(&self, sin_phi: f64, cos_phi: f64) -> f64 {
        let r = self.con_rod / (0.5 * self.stroke);
        self.clearance_volume()
            + 0.5
                * self.cylinder_displacement()
                * (1.0 + r - cos_phi - (r * r - sin_phi * sin_phi).sqrt())
    }

    /// Mean piston speed c_m = 2 S n / 60 (thesis 5.1) [m/s] for `n_e` [rpm].
    pub fn mean_piston_speed(&self, n_e: f64) -> f64 {
        2.0 * self.stroke * n_e / 60.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn displacements_match_table_3_1() {
        let ld = EngineGeometry::light_duty();
        assert!(
            (ld.displacement() - 2.987e-3).abs() < 0.005e-3,
            "{}",
            ld.displacement()
        );
        let hd = EngineGeometry::heavy_duty();
        assert!(
            (hd.displacement() - 6.5e-3).abs() < 0.1e-3,
            "{}",
            hd.displacement()
        );
    }

    #[test]
    fn slider_crank_volume_at_tdc_and_bdc() {
        let g = EngineGeometry::light_duty();
        let vc = g.clearance_volume();
        assert!((g.volume(0.0) - vc).abs() < 1e-15);
        assert!((g.volume(180.0) / vc - g.compression_ratio).abs() < 1e-9);
        assert!((g.volume(-90.0) - g.volume(90.0)).abs() < 1e-15);
        // At 90 deg the piston is past mid stroke (rod angularity): V > V_c + V_d/2.
        assert!(g.volume(90.0) > vc + 0.5 * g.cylinder_displacement());
    }

    #[test]
    fn validate_accepts_builtins_and_refuses_with_field_path() {
        EngineGeometry::light_duty().validate("g").unwrap();
        EngineGeometry::heavy_duty().validate("g").unwrap();
        type Breaker = fn(&mut EngineGeometry);
        let cases: [(Breaker, &str); 12] = [
            (|g| g.bore = 0.0, "g.bore"),
            (|g| g.stroke = 1.0, "g.stroke"),
            (|g| g.con_rod = 0.05, "g.con_rod"),
            (|g| g.compression_ratio = 5.0, "g.compression_ratio"),
            (|g| g.cylinders = 0, "g.cylinders"),
            (|g| g.nozzle_holes = 0, "g.nozzle_holes"),
            (|g| g.nozzle_diameter = 1e-3, "g.nozzle_diameter"),
            (|g| g.nozzle_discharge = 1.2, "g.nozzle_discharge"),
            (|g| g.cetane_number = 10.0, "g.cetane_number"),
            (|g| g.lower_heating_value = 1e6, "g.lower_heating_value"),
            (|g| g.stoich_afr = 30.0, "g.stoich_afr"),
            (|g| g.polytropic_exponent = 1.6, "g.polytropic_exponent"),
        ];
        for (break_it, field) in cases {
            let mut g = EngineGeometry::light_duty();
            break_it(&mut g);
            assert_eq!(g.validate("g").unwrap_err().field, field);
        }
    }
}
