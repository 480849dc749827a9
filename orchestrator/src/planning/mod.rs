//! Around the study: the planner's commands and the bus's smoke run. The grasp [`models`]
//! (the shipped demonstrations, fitting, model files checked on loading) are what the others
//! stand on: [`model_show`] prints a planner's objective (`telestudy model show`) and the
//! divergence matrix over the hands (`telestudy model divergence`), [`plan_lines`] answers planning
//! problems as JSON lines (`telestudy plan`). The [`smoke`] run publishes one message on every
//! catalogue channel and reports what came back (`telestudy smoke`).

pub mod model_show;
pub mod models;
pub mod plan_lines;
pub mod smoke;
