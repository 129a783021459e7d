//! Schemes: named bundles of plugins, a model as a paper states it.

use crate::dim::Dim;
use crate::plugin::{SphPlugin, SphScheme};
use crate::systems::density::SummationDensity;
use crate::systems::dissipation::{
    DissipationPlugin, FourthMomentCorrected, MonaghanClearyGingold,
};
use crate::systems::entropy::EntropyForm;
use crate::systems::eos::EosPlugin;
use crate::systems::eos::EquationOfState;
use crate::systems::pressure::PressureForce;
use bevy_ecs::prelude::Resource;

/// The model of Colagrossi, Durante, Bonet Avalos & Souto-Iglesias, Phys. Rev. E 96, 023101
/// (2017): summation density and volume (II.13, II.16), the equation of state `e(rho, s)`
/// (II.3, II.4), the pressure force (II.19), the Monaghan-Cleary-Gingold dissipation (II.43)
/// and the entropy equation (II.12) that returns the dissipated energy as heat, so the total
/// energy is conserved (II.7-II.11).
///
/// By default the MCG pairs carry the fourth-moment correction
/// ([`FourthMomentCorrected`]): on a square or cubic lattice the literal II.43 carries a shear
/// viscosity 4% (h/dx = 2) to 20% (h/dx = 1.3) below the `mu` set, the corrected pairs carry
/// it within 0.3% (2D, n = 80) at every h/dx, at the price of one more pair pass (about 1.8x
/// the step in 2D, 3x in 3D). [`uncorrected`](Self::uncorrected) is II.43 as the paper writes it.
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
/// assert_eq!(meta.get("dissipation_correction"), Some("fourth-moment"));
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
    /// Weight the MCG pairs with the fourth-moment correction (default `true`).
    pub fourth_moment: bool,
}

impl<E> Colagrossi2017<E> {
    /// The paper's model with equation of state `eos` and shear viscosity `mu` (Pa s).
    pub fn new(eos: E, mu: f64) -> Self {
        Self {
            eos,
            mu,
            entropy: EntropyForm::default(),
            fourth_moment: true,
        }
    }

    /// The same model with II.43 exactly as the paper writes it: no fourth-moment
    /// correction (cheaper; its shear viscosity depends on the lattice, see the type's doc).
    pub fn uncorrected(mut self) -> Self {
        self.fourth_moment = false;
        self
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
            if self.fourth_moment {
                Box::new(FourthMomentCorrected(MonaghanClearyGingold { mu: self.mu }))
            } else {
                Box::new(DissipationPlugin(MonaghanClearyGingold { mu: self.mu }))
            },
            Box::new(self.entropy),
        ]
    }
}
