//! Air density from weather conditions (docs/model.md): moist air as an ideal-gas
//! mixture of dry air and water vapour, Buck (1981) saturation pressure and
//! the ICAO standard atmosphere for pressure from altitude.

/// Specific gas constant of dry air, J/(kg·K).
pub(crate) const R_DRY_AIR: f64 = 287.058;
/// Specific gas constant of water vapour, J/(kg·K).
pub(crate) const R_WATER_VAPOUR: f64 = 461.495;
/// Sea-level pressure of the ICAO standard atmosphere, Pa.
pub(crate) const ICAO_SEA_LEVEL_PA: f64 = 101_325.0;
/// Air density used when nothing else is known (documented default), kg/m³.
pub(crate) const DEFAULT_AIR_DENSITY_KG_M3: f64 = 1.225;

/// Pressure (Pa) at `altitude_m` in the ICAO standard atmosphere
/// (troposphere: 15 °C at sea level, lapse rate 6.5 K/km).
pub(crate) fn icao_pressure_pa(altitude_m: f64) -> f64 {
    ICAO_SEA_LEVEL_PA * (1.0 - 2.255_77e-5 * altitude_m).powf(5.255_88)
}

/// Saturation vapour pressure over water (Pa) at `temperature_c`, Buck (1981):
/// e_s = 611.21 · exp((18.678 − T/234.5) · T / (257.14 + T)).
pub(crate) fn saturation_vapour_pressure_pa(temperature_c: f64) -> f64 {
    let t = temperature_c;
    611.21 * ((18.678 - t / 234.5) * (t / (257.14 + t))).exp()
}

/// Density (kg/m³) of moist air at `temperature_c`, total `pressure_pa` and
/// relative humidity `relative_humidity` (fraction 0–1):
/// ρ = p_d/(R_d·T) + p_v/(R_v·T), p_v = RH·e_s(T), p_d = p − p_v.
pub(crate) fn moist_air_density_kg_m3(temperature_c: f64, pressure_pa: f64, relative_humidity: f64) -> f64 {
    let kelvin = temperature_c + 273.15;
    let vapour_pa = relative_humidity * saturation_vapour_pressure_pa(temperature_c);
    let dry_pa = pressure_pa - vapour_pa;
    dry_pa / (R_DRY_AIR * kelvin) + vapour_pa / (R_WATER_VAPOUR * kelvin)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icao_standard_day_at_sea_level_is_1_225() {
        let rho = moist_air_density_kg_m3(15.0, icao_pressure_pa(0.0), 0.0);
        assert!((rho - 1.2250).abs() < 5e-4, "{rho}");
    }

    #[test]
    fn icao_pressure_at_1500_m_matches_the_table() {
        // ICAO table: 84 556 Pa at 1500 m.
        assert!((icao_pressure_pa(1500.0) - 84_556.0).abs() < 20.0);
    }

    #[test]
    fn buck_saturation_pressure_at_20_c() {
        // Buck (1981): 2.3389 kPa at 20 °C.
        assert!((saturation_vapour_pressure_pa(20.0) - 2338.8).abs() < 1.0);
    }

    #[test]
    fn humid_air_is_lighter_than_dry_air() {
        let dry = moist_air_density_kg_m3(25.0, 101_325.0, 0.0);
        let humid = moist_air_density_kg_m3(25.0, 101_325.0, 1.0);
        assert!(humid < dry);
        // Hand calculation: p_v = 3168 Pa; ρ = 98157/(287.058·298.15) + 3168/(461.495·298.15).
        assert!((humid - 1.16988).abs() < 1e-3, "{humid}");
    }
}
