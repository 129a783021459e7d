//! Schemes: named bundles of plugins, a model as a paper states it.

use crate::dim::Dim;
use crate::eos::EquationOfState;
use crate::plugin::{SphPlugin, SphScheme};
use crate::resources::EntropyForm;
use crate::systems::density::SummationDensity;
use crate::systems::dissipation::{DissipationPlugin, MonaghanClearyGingold};
use crate::systems::eos::EosPlugin;
use crate::systems::pressure::PressureForce;
use bevy_ecs::prelude::Resource;

/// The model of Colagrossi, Durante, Bonet Avalos & Souto-Iglesias, Phys. Rev. E 96, 023101
/// (2017): summation density and volume (II.13, II.16), the equation of state `e(rho, s)`
/// (II.3, II.4), the pressure force (II.19), the Monaghan-Cleary-Gingold dissipation (II.43)
/// and the entropy equation (II.12) that returns the dissipated energy as heat, so the total
/// energy is conserved (II.7-II.11).
///
/// ```
/// use ecsph::prelude::*;
///
/// let sim = Simulation::<D2>::builder()
///     .kernel(KernelKind::WendlandC2, 0.026)
///     .scheme(Colagrossi2017::new(WeaklyCompressible::linear(1.0, 10.0), 0.01))
///     .build()
///     .unwrap();
/// let meta = sim.world().resource::<RunMetadata>();
/// assert_eq!(meta.get("scheme"), Some("colagrossi2017"));
/// assert_eq!(meta.get("dissipation"), Some("mcg"));
/// assert_eq!(meta.get("entropy"), Some("pairwise_split"));
/// ```
#[derive(Copy, Clone, Debug)]
pub struct Colagrossi2017<E> {
    /// The equation of state.
    pub eos: E,
    /// Shear viscosity `mu` (Pa s).
    pub mu: f64,
    /// How the viscous heating enters the entropy (default: the pairwise split, see
    /// [`EntropyForm`]; [`EntropyForm::Paper`] is II.12 literally).
    pub entropy: EntropyForm,
}

impl<E> Colagrossi2017<E> {
    /// The paper's model with equation of state `eos` and shear viscosity `mu` (Pa s).
    pub fn new(eos: E, mu: f64) -> Self {
        Self {
            eos,
            mu,
            entropy: EntropyForm::default(),
        }
    }

    /// The same model with the heating of II.12 in the given form.
    pub fn entropy(mut self, form: EntropyForm) -> Self {
        self.entropy = form;
        self
    }
}

impl<D: Dim, E: EquationOfState + Resource + Clone> SphScheme<D> for Colagrossi2017<E> {
    fn name(&self) -> &'static str {
        "colagrossi2017"
    }
    fn plugins(self) -> Vec<Box<dyn SphPlugin<D>>> {
        vec![
            Box::new(SummationDensity),
            Box::new(EosPlugin(self.eos)),
            Box::new(PressureForce),
            Box::new(DissipationPlugin(MonaghanClearyGingold { mu: self.mu })),
            Box::new(self.entropy),
        ]
    }
}
